//! AFL++ target: poco's MCAP pose-sequence reader on arbitrary bytes.
fn main() {
    let file = poco_afl::scratch_file("mcap");
    afl::fuzz!(|bytes: &[u8]| {
        poco_afl::put(&file, bytes);
        match poco_data::PoseSequenceReader::open(&file) {
            Ok(reader) => {
                for sequence in reader {
                    if let Err(e) = sequence {
                        poco_afl::refused(&e.to_string(), &file);
                        break;
                    }
                }
            }
            Err(e) => poco_afl::refused(&e.to_string(), &file),
        }
    });
}
