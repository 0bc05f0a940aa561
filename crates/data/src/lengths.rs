//! Declared lengths inside MCAP records, checked against the record before it is parsed.
//!
//! The `mcap` crate's record parser reserves a string, byte field or map for the length the
//! record declares before reading it: a flipped length byte in a metadata record made it
//! reserve 960 MB (found by `tests/fuzz.rs`'s allocation bound). [`check_record`] walks the
//! fields of every record kind of the MCAP specification (<https://mcap.dev/spec>) and refuses a
//! record whose strings, byte fields, arrays or maps claim more bytes than the record holds, so
//! the parser is only ever handed lengths it can satisfy and allocates at most the record's size.

use mcap::records::op;

/// A cursor over one record's body.
struct Fields<'a> {
    data: &'a [u8],
    at: usize,
    record: &'static str,
}

impl<'a> Fields<'a> {
    fn remaining(&self) -> usize {
        self.data.len() - self.at
    }

    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.remaining() as u64 {
            return Err(format!(
                "{} record: {what} declares {n} bytes, but only {} remain in the record",
                self.record,
                self.remaining()
            ));
        }
        let out = &self.data[self.at..self.at + n as usize];
        self.at += n as usize;
        Ok(out)
    }

    fn fixed(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        let mut w = [0u8; 8];
        w.copy_from_slice(b);
        Ok(u64::from_le_bytes(w))
    }

    /// A u32-prefixed string or byte field (or array).
    fn prefixed(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }

    /// A u32-prefixed map whose entries `entry` checks within the map's bytes.
    fn map(
        &mut self,
        what: &str,
        entry: impl Fn(&mut Fields<'a>) -> Result<(), String>,
    ) -> Result<(), String> {
        let bytes = self.prefixed(what)?;
        let mut inner = Fields {
            data: bytes,
            at: 0,
            record: self.record,
        };
        while inner.remaining() > 0 {
            entry(&mut inner)?;
        }
        Ok(())
    }
}

fn string_pair(f: &mut Fields<'_>) -> Result<(), String> {
    f.prefixed("a map key")?;
    f.prefixed("a map value")?;
    Ok(())
}

fn id_offset(f: &mut Fields<'_>) -> Result<(), String> {
    f.fixed(2 + 8, "a map entry")
}

/// Checks every length `data` (the body of a record with `opcode`) declares; unknown opcodes
/// pass (the parser does not look inside them).
pub(crate) fn check_record(opcode: u8, data: &[u8]) -> Result<(), String> {
    let name = |record| Fields {
        data,
        at: 0,
        record,
    };
    match opcode {
        op::HEADER => {
            let mut f = name("header");
            f.prefixed("the profile")?;
            f.prefixed("the library")?;
        }
        op::SCHEMA => {
            let mut f = name("schema");
            f.fixed(2, "the id")?;
            f.prefixed("the name")?;
            f.prefixed("the encoding")?;
            f.prefixed("the data")?;
        }
        op::CHANNEL => {
            let mut f = name("channel");
            f.fixed(4, "the ids")?;
            f.prefixed("the topic")?;
            f.prefixed("the message encoding")?;
            f.map("the metadata", string_pair)?;
        }
        op::MESSAGE => name("message").fixed(2 + 4 + 8 + 8, "the header")?,
        op::MESSAGE_INDEX => {
            let mut f = name("message index");
            f.fixed(2, "the channel id")?;
            f.prefixed("the records")?;
        }
        op::CHUNK_INDEX => {
            let mut f = name("chunk index");
            f.fixed(4 * 8, "the times and offsets")?;
            f.map("the message index offsets", id_offset)?;
            f.fixed(8, "the message index length")?;
            f.prefixed("the compression")?;
            f.fixed(2 * 8, "the sizes")?;
        }
        op::ATTACHMENT => {
            let mut f = name("attachment");
            f.fixed(2 * 8, "the times")?;
            f.prefixed("the name")?;
            f.prefixed("the media type")?;
            let n = f.u64("the data length")?;
            f.fixed(n, "the data")?;
        }
        op::ATTACHMENT_INDEX => {
            let mut f = name("attachment index");
            f.fixed(5 * 8, "the offsets, times and size")?;
            f.prefixed("the name")?;
            f.prefixed("the media type")?;
        }
        op::STATISTICS => {
            let mut f = name("statistics");
            f.fixed(8 + 2 + 4 * 4 + 2 * 8, "the counts and times")?;
            f.map("the channel message counts", id_offset)?;
        }
        op::METADATA => {
            let mut f = name("metadata");
            f.prefixed("the name")?;
            f.map("the metadata", string_pair)?;
        }
        op::METADATA_INDEX => {
            let mut f = name("metadata index");
            f.fixed(2 * 8, "the offset and length")?;
            f.prefixed("the name")?;
        }
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    fn metadata(name: &str, pairs: &[(&str, &str)]) -> Vec<u8> {
        let mut map = Vec::new();
        for (k, v) in pairs {
            map.extend(string(k));
            map.extend(string(v));
        }
        let mut out = string(name);
        out.extend((map.len() as u32).to_le_bytes());
        out.extend(map);
        out
    }

    #[test]
    fn a_well_formed_metadata_record_passes_and_parses() {
        let data = metadata("episode", &[("seed", "7"), ("task", "plug-insert")]);
        check_record(op::METADATA, &data).unwrap();
        match mcap::parse_record(op::METADATA, &data).unwrap() {
            mcap::records::Record::Metadata(m) => {
                assert_eq!(m.name, "episode");
                assert_eq!(m.metadata["task"], "plug-insert");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn lengths_beyond_the_record_are_refused_before_parsing() {
        let data = metadata("episode", &[("seed", "7")]);
        // The name's length, the map's length, and a value's length, each made huge.
        for (at, what) in [
            (0usize, "the name"),
            (11, "the metadata"),
            (23, "a map value"),
        ] {
            let mut bad = data.clone();
            bad[at..at + 4].copy_from_slice(&0xF000_0000u32.to_le_bytes());
            let e = check_record(op::METADATA, &bad).unwrap_err();
            assert!(e.contains(what) && e.contains("4026531840"), "{at}: {e}");
        }
        // A truncated fixed header.
        let e = check_record(op::MESSAGE, &[0u8; 10]).unwrap_err();
        assert!(e.contains("message record"), "{e}");
        let mut att = vec![0u8; 16];
        att.extend(string("a"));
        att.extend(string("b"));
        att.extend(u64::MAX.to_le_bytes());
        let e = check_record(op::ATTACHMENT, &att).unwrap_err();
        assert!(e.contains("the data"), "{e}");
    }
}
