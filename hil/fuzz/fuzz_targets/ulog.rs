//! The ULog readers on arbitrary bytes: no panic; an error points inside the input; the push
//! parser yields the same messages however the input is split into chunks.
#![no_main]

use slung_proto::ulog::file::{UlogFile, UlogFileError};
use slung_proto::ulog::stream::StreamParser;

/// Every message (by offset) and error the push parser reports, feeding `chunk` bytes at a time.
fn parse_in_chunks(data: &[u8], chunk: usize) -> Vec<String> {
    let mut parser: StreamParser = StreamParser::new();
    let mut seen = Vec::new();
    for part in data.chunks(chunk) {
        parser.push(part, |item| {
            seen.push(match item {
                Ok(p) => format!("{} {:?}", p.offset, p.message),
                Err(e) => format!("error {e}"),
            })
        });
    }
    seen.push(format!("{:?}", parser.finish()));
    seen
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    for parsed in [UlogFile::parse(data), UlogFile::parse_lenient(data)] {
        if let Err(UlogFileError::Invalid { problem, .. }) = parsed {
            assert!(problem.offset() <= data.len() as u64, "{problem} is past the end");
        }
    }
    let whole = parse_in_chunks(data, data.len().max(1));
    let split = 1 + usize::from(data.first().copied().unwrap_or(0)) % 97;
    assert_eq!(whole, parse_in_chunks(data, split), "chunks of {split} bytes");
});
