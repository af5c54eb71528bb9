//! Which SIMD kernel sets the "same answer on every instruction set" tests must compare.
//!
//! A test that loops over the kernel sets this CPU runs compares nothing on a CPU without
//! them, and passes. So the tests ask here what the machine is expected to run:
//! `FARSIGHT_EXPECT_ISA` (`avx512`, `avx2` or `none`), which `.ci/run` sets from
//! `/proc/cpuinfo`, a source independent of the detection under test; unset (a developer's
//! run), the detected level is taken as it is. A machine that runs less than it is
//! expected to fails the test instead of comparing the reference with itself.

use crate::stereo::aggregate::{Isa, IsaLevel};

/// The kernel level this machine must cover: `FARSIGHT_EXPECT_ISA`, else the detected one.
pub(crate) fn expected_level() -> IsaLevel {
    match std::env::var("FARSIGHT_EXPECT_ISA").as_deref() {
        Ok("avx512") => IsaLevel::Avx512,
        Ok("avx2") => IsaLevel::Avx2,
        Ok("none") => IsaLevel::Scalar,
        Ok(other) => panic!("FARSIGHT_EXPECT_ISA={other}: expected avx512, avx2 or none"),
        Err(_) => Isa::detect().level(),
    }
}

/// The fast kernel sets to compare with the scalar reference (every set above it that
/// this CPU runs), after checking that they reach [`expected_level`].
pub(crate) fn fast_sets() -> Vec<Isa> {
    let detected = Isa::detect().level();
    let expected = expected_level();
    assert!(
        detected >= expected,
        "this CPU runs kernels up to {detected:?}, the test expects {expected:?} \
         (FARSIGHT_EXPECT_ISA): the fast kernels would not be compared"
    );
    Isa::all().into_iter().skip(1).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_expected_sets_are_compared() {
        let sets = fast_sets();
        let levels: Vec<IsaLevel> = sets.iter().map(|isa| isa.level()).collect();
        match expected_level() {
            IsaLevel::Scalar => {}
            IsaLevel::Avx2 => assert!(levels.contains(&IsaLevel::Avx2), "{levels:?}"),
            IsaLevel::Avx512 => assert_eq!(levels, [IsaLevel::Avx2, IsaLevel::Avx512]),
        }
    }
}
