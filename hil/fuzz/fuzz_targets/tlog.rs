//! The tlog reader on arbitrary bytes: no panic; records and errors lie inside the input, in order.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    match slung_logs::tlog::parse(data, Path::new("fuzz.tlog")) {
        Ok(log) => {
            let offsets: Vec<u64> = log.records.iter().map(|r| r.offset).collect();
            assert!(offsets.windows(2).all(|w| w[0] < w[1]), "records out of order");
            assert!(offsets.iter().all(|&o| o < data.len() as u64), "a record past the end");
        }
        Err(e) => assert!(e.offset <= data.len() as u64, "{e} is past the end"),
    }
});
