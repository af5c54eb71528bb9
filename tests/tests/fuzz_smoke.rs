//! The fuzz targets for a few seconds in CI: a fixed number of seeded executions of each
//! (the real seeds first, which must all decode), and no crash or finding.
//! `cargo bench -p farsight-tests --bench fuzz` is the long run.

use std::time::Duration;

use farsight_tests::fuzz::{self, Budget, CountingAlloc, targets};

// Heap measured as in the bench; this binary holds this one test, so nothing else
// allocates while a target runs.
#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Executions per target, seeds included.
const EXECS: u64 = 300;

#[test]
fn every_target_survives_a_short_seeded_run() {
    let dir = fuzz::crash_dir();
    let budget = Budget {
        time: Duration::from_secs(20),
        max_execs: EXECS,
    };
    let mut failures = Vec::new();
    for mut target in targets::all(false) {
        let report = fuzz::run(&mut target, budget, 13, &dir);
        print!("{}", report.render());
        // Debug builds are slower: only crashes and memory count here, not time.
        let findings: Vec<_> = report
            .findings
            .iter()
            .filter(|f| f.kind != "slow")
            .collect();
        if !findings.is_empty() || !report.failing_seeds.is_empty() {
            failures.push(report.name);
        }
        assert!(report.execs > 0, "{} ran nothing", report.name);
    }
    assert!(fuzz::counting(), "the counting allocator is installed");
    assert!(failures.is_empty(), "targets with findings: {failures:?}");
}
