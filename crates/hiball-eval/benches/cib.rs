//! Measurements per second through the CIB protocol over TCP loopback, with a
//! window of 1, 4 and 16 requests outstanding, beside the in-process simulator on the same
//! request stream. The paper's system makes "more than 2,000 pose estimates per second" (§1.3),
//! one per measurement.
//!
//! The device (a [`CibDevice`] around a [`Lab`], in its own thread) answers as fast as it can:
//! its measurement clock is simulated, not waited for, so this measures the protocol, the
//! link and the simulator, not the 330 µs dark-light-dark cycle (≈ 3,000/s) a real board takes.
//! The stream: every LED of the UNC ceiling once, taken round-robin from the four ceiling ports
//! (interleaved, §4.3), each read with view `k mod 26` at 1 A and 4 integrations, so no LED is
//! flashed again within its duty cycle. One iteration = 256 measurements.
//!
//! Run: `cargo bench -p hiball-eval --bench cib -- --warm-up-time 1 --measurement-time 3`
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use hiball::ball::ViewId;
use hiball::ceiling::{Ceiling, LedId};
use hiball::cib::{CibDevice, CibHost, DeviceConfig, HostConfig, TcpConnector};
use hiball::device::{Hardware, MeasureRequest};
use hiball::motion::{generated_path, Room};
use hiball::sensor::LedDrive;
use hiball::sim::{Lab, LabConfig};
use std::hint::black_box;

const BATCH: usize = 256;

fn lab() -> Lab {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("stationary", 600.0, 1, &room).expect("built-in path");
    Lab::new(ceiling, vec![path], LabConfig::default()).expect("lab")
}

fn requests(ceiling: &Ceiling) -> Vec<MeasureRequest> {
    let mut by_port: Vec<Vec<u32>> = vec![Vec::new(); 4];
    for led in ceiling.leds() {
        by_port[led.address.port as usize].push(led.id.0);
    }
    let longest = by_port.iter().map(Vec::len).max().unwrap_or(0);
    let mut out = Vec::new();
    for i in 0..longest {
        for port in &by_port {
            if let Some(&led) = port.get(i) {
                let k = out.len();
                out.push(MeasureRequest { ball: 0, view: ViewId((k % 26) as u8), led: LedId(led), drive: LedDrive { current_a: 1.0, integrations: 4 } });
            }
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("cib");
    g.throughput(Throughput::Elements(BATCH as u64));
    let mut in_process = lab();
    let reqs = requests(in_process.ceiling());
    let mut k = 0;
    g.bench_function("in_process", |b| {
        b.iter(|| {
            for _ in 0..BATCH {
                black_box(in_process.measure(&reqs[k % reqs.len()]).expect("measure"));
                k += 1;
            }
        })
    });
    for window in [1u8, 4, 16] {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
        let addr = listener.local_addr().expect("addr").to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let l = lab();
        let ceiling = l.ceiling().clone();
        let designs = vec![l.design(0).clone()];
        let quiet: hiball::cib::LogFn = Arc::new(|_: &str| {});
        let mut device = CibDevice::new(l, ceiling.clone(), &designs, DeviceConfig { log: quiet.clone(), ..DeviceConfig::default() }).expect("device");
        let t = std::thread::spawn(move || device.serve_tcp(&listener, &mut || s.load(Ordering::Relaxed)).expect("serve"));
        let mut host = CibHost::connect(TcpConnector::new(addr, 1.0).expect("connector"), &ceiling, LabConfig::default().sensor, HostConfig { window, log: quiet, ..HostConfig::default() })
            .expect("connect");
        let mut k = 0;
        g.bench_with_input(BenchmarkId::new("tcp_loopback_window", window), &window, |b, _| {
            let mut out = Vec::with_capacity(BATCH);
            b.iter(|| {
                let batch: Vec<MeasureRequest> = (0..BATCH).map(|i| reqs[(k + i) % reqs.len()]).collect();
                k += BATCH;
                out.clear();
                host.measure_all(&batch, &mut out).expect("measure");
                black_box(&out);
            })
        });
        let stats = *host.stats();
        drop(host);
        stop.store(true, Ordering::Relaxed);
        let _ = t.join();
        assert_eq!((stats.crc_errors, stats.outage_misses), (0, 0), "a clean loopback link");
        eprintln!("window {window}: {} retransmissions (scheduling stalls) in {} measurements", stats.retransmits, stats.measurements);
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
