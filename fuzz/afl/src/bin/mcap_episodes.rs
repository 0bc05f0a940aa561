//! AFL++ target: poco's MCAP episode reader on arbitrary bytes.
fn main() {
    let file = poco_afl::scratch_file("mcap");
    afl::fuzz!(|bytes: &[u8]| {
        poco_afl::put(&file, bytes);
        match poco_data::EpisodeReader::open(&file) {
            Ok(reader) => {
                for episode in reader {
                    if let Err(e) = episode {
                        poco_afl::refused(&e.to_string(), &file);
                        break;
                    }
                }
            }
            Err(e) => poco_afl::refused(&e.to_string(), &file),
        }
    });
}
