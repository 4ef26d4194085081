//! ULog read throughput on PX4's sample.ulg: the whole file parsed and every topic decoded.
//! Compare with `python proto/benches/ulog_read_pyulog.py` (pyulog on the same file).
//!
//! On a loaded machine wall time is noisy; `ULOG_READ_CPU_RUNS=200 cargo bench -p slung-proto
//! --bench ulog_read` instead reads the file that many times and prints the mean on-CPU time per
//! read (user + system, from Linux's `/proc/thread-self/schedstat`), the figure the pyulog script
//! gives as `cpu_mean_s`.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group};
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

/// Nanoseconds this thread has run on a CPU (Linux), if the kernel tells.
fn thread_cpu_ns() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    stat.split_whitespace().next()?.parse().ok()
}

/// `runs` reads of sample.ulg as in `open_sample_ulg`, timed by CPU and wall clock; prints JSON.
fn cpu_report(runs: u32) {
    let runs = runs.max(1);
    black_box(UlogFile::open(SAMPLE).expect("sample.ulg reads"));
    let (cpu0, wall0) = (thread_cpu_ns(), Instant::now());
    for _ in 0..runs {
        black_box(UlogFile::open(black_box(SAMPLE)).expect("sample.ulg reads"));
    }
    let wall_s = wall0.elapsed().as_secs_f64() / f64::from(runs);
    let cpu_s = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) => format!("{}", (b - a) as f64 * 1e-9 / f64::from(runs)),
        _ => String::from("null"),
    };
    println!(
        r#"{{"tool": "slung-proto", "file": "{SAMPLE}", "runs": {runs}, "cpu_mean_s": {cpu_s}, "wall_mean_s": {wall_s}}}"#
    );
}

criterion_group!(benches, ulog_read);

fn main() {
    if let Some(runs) = std::env::var("ULOG_READ_CPU_RUNS").ok().and_then(|v| v.parse().ok()) {
        cpu_report(runs);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
