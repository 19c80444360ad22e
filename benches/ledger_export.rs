//! `ledger export --parquet` at a line's scale: 1 000 000 synthetic measurements (10 000
//! campaigns of 10 trials over 1 000 units, ten measurements and a flag per trial, a campaign an
//! hour: 417 UTC days; `common::fill`) exported three times, each timed whole (reading the
//! ledger and writing the files), the median said with the files' size. Not sampled by
//! criterion: one export is the figure a user waits for (target < 5 s).
//! `cargo bench --bench ledger_export`; without `--bench` (cargo's test mode) a hundredth of it.

mod common;

use common::{cpu_seconds, fill, full_scale, Write, FIGURES, TRIALS};
use launchbench::shell::ledger::{parquet, Ledger, TrialFilter};
use std::path::Path;
use std::time::Instant;

fn size(p: &Path) -> u64 {
    std::fs::read_dir(p).map_or(0, |d| {
        d.flatten()
            .map(|e| {
                let m = e.metadata().unwrap();
                if m.is_dir() {
                    size(&e.path())
                } else {
                    m.len()
                }
            })
            .sum()
    })
}

fn main() {
    let campaigns = if full_scale() { 10_000 } else { 100 };
    let dir = std::env::temp_dir().join(format!("launchbench-bench-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("line.sqlite");
    let t = Instant::now();
    fill(&path, campaigns, FIGURES.len(), Write::PerCampaign);
    let filled = t.elapsed().as_secs_f64();
    let l = Ledger::open_existing(&path).unwrap();
    let (mut times, mut cpu) = (Vec::new(), Vec::new());
    let mut last = None;
    for run in 0..3 {
        let lake = dir.join(format!("lake-{run}"));
        let (t, c) = (Instant::now(), cpu_seconds());
        let done = parquet::export(&l, &TrialFilter::default(), &lake, false).unwrap();
        times.push(t.elapsed().as_secs_f64());
        cpu.push(cpu_seconds() - c);
        last = Some((lake, done));
    }
    let (lake, done) = last.unwrap();
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    let took = times[1];
    let measurements = done.tables.iter().find(|t| t.table == "measurements").unwrap();
    assert_eq!(measurements.rows, campaigns * TRIALS as usize * FIGURES.len());
    println!(
        "ledger export: {} measurements, {} trials, {} flags in {} daily partitions: {took:.2} s (median of {:.2}, {:.2}, {:.2} s; {:.0} measurements/s; CPU {:.2} s, median), {:.1} MB of Parquet (the ledger {:.1} MB, filled in {filled:.1} s)",
        measurements.rows,
        done.tables[1].rows,
        done.tables[3].rows,
        measurements.partitions.len(),
        times[0],
        times[1],
        times[2],
        measurements.rows as f64 / took,
        cpu[1],
        size(&lake) as f64 / 1e6,
        std::fs::metadata(&path).unwrap().len() as f64 / 1e6,
    );
    let _ = std::fs::remove_dir_all(&dir);
}
