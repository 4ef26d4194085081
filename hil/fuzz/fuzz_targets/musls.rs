//! The musls log reader on arbitrary text: no panic; an error names a line of the input.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Err(e) = slung_logs::musls::parse(&text, Path::new("fuzz.txt")) {
        assert!(e.line <= text.lines().count().max(1), "{e} names a line past the end");
    }
});
