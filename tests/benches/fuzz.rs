//! Fuzzing of the decoders that read untrusted bytes: the CBOR frame decoder, the
//! multipart path (directly and through the real router), the image decoders and the LAGR
//! MAT-file reader (`farsight_tests::fuzz`; coverage-less, on stable Rust).
//!
//! `cargo bench -p farsight-tests --bench fuzz`
//!
//! | variable | meaning | default |
//! |---|---|---|
//! | `FARSIGHT_FUZZ_SECONDS` | time per target | 30 |
//! | `FARSIGHT_FUZZ_SEED` | random seed (a run is repeatable for a given seed and execution count) | 1 |
//! | `FARSIGHT_FUZZ_TARGETS` | comma-separated target names | all |
//! | `FARSIGHT_FUZZ_OUTCOMES` | outcome lines printed per target (most frequent first) | 12 |
//! | `FARSIGHT_FUZZ_REPLAY` | a saved input (`target/fuzz-crashes/<target>-<hash>.bin`): run it once, panics printed | |
//!
//! Prints per target the executions, executions per second, the distinct outcomes (ok
//! kinds and error kinds, with counts), the crashes (panics caught with `catch_unwind`,
//! and single allocations over the target's cap) and other findings (a peak heap over the
//! target's budget, a slow execution), each with its saved input. Exits 1 when a target
//! crashed.

use std::time::Duration;

use farsight_tests::fuzz::{self, Budget, CountingAlloc, targets};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() {
    // `cargo bench` passes `--bench`; nothing else is read from the command line.
    let mut targets = targets::all(true);
    if let Some(file) = std::env::var_os("FARSIGHT_FUZZ_REPLAY") {
        match fuzz::replay(&mut targets, std::path::Path::new(&file)) {
            Ok(outcome) => println!("outcome: {outcome}"),
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(2);
            }
        }
        return;
    }
    let env = |name: &str, default: u64| -> u64 {
        std::env::var(name)
            .ok()
            .map(|v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("{name} must be a whole number, not {v:?}"))
            })
            .unwrap_or(default)
    };
    let seconds = env("FARSIGHT_FUZZ_SECONDS", 30);
    let seed = env("FARSIGHT_FUZZ_SEED", 1);
    let only: Option<Vec<String>> = std::env::var("FARSIGHT_FUZZ_TARGETS")
        .ok()
        .map(|v| v.split(',').map(|s| s.trim().to_owned()).collect());
    let budget = Budget {
        time: Duration::from_secs(seconds),
        max_execs: u64::MAX,
    };
    let dir = fuzz::crash_dir();
    println!(
        "fuzzing {seconds} s per target, seed {seed}, crash inputs to {} (heap measured: {})",
        dir.display(),
        fuzz::counting()
    );
    let mut crashed = false;
    let mut totals = (0u64, 0u64);
    for target in &mut targets {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|n| n == target.name))
        {
            continue;
        }
        let report = fuzz::run(target, budget, seed, &dir);
        print!("{}", report.render());
        totals.0 += report.execs;
        totals.1 += report.crashes();
        crashed |= report.crashes() > 0;
    }
    println!("total: {} executions, {} crashes", totals.0, totals.1);
    if crashed {
        std::process::exit(1);
    }
}
