//! ULog read throughput on PX4's sample.ulg: the whole file parsed and every topic decoded.
//! Compare with `python proto/benches/ulog_read_pyulog.py` (pyulog on the same file).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use slung_proto::ulog::file::UlogFile;
use slung_proto::ulog::stream::StreamParser;

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/px4-ulog/sample.ulg");

fn ulog_read(c: &mut Criterion) {
    let bytes = std::fs::read(SAMPLE).unwrap_or_else(|e| panic!("{SAMPLE}: {e}"));
    let mut group = c.benchmark_group("ulog_read");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    // What pyulog's ULog(path) does: read the file, decode every topic into columns.
    group.bench_function("open_sample_ulg", |b| {
        b.iter(|| {
            let u = UlogFile::open(black_box(SAMPLE)).expect("sample.ulg reads");
            assert_eq!(u.datasets.len(), 15);
            u
        })
    });
    group.bench_function("parse_sample_ulg_in_memory", |b| {
        b.iter(|| UlogFile::parse(black_box(&bytes)).expect("sample.ulg parses"))
    });
    // The no_std stream layer alone, fed in 4 KiB chunks (as from an SD card).
    group.bench_function("stream_sample_ulg_4k_chunks", |b| {
        let mut parser = Box::new(StreamParser::<{ slung_proto::ulog::MAX_MESSAGE_LEN }>::new());
        b.iter(|| {
            *parser = StreamParser::new();
            let mut n = 0usize;
            for chunk in bytes.chunks(4096) {
                parser.push(black_box(chunk), |item| {
                    n += usize::from(item.is_ok());
                });
            }
            parser.finish().expect("sample.ulg ends cleanly");
            n
        })
    });
    group.finish();
}

criterion_group!(benches, ulog_read);
criterion_main!(benches);
