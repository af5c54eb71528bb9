//! The working memory of one frame, known before any of it is allocated.
//!
//! [`frame_bytes`] bounds from above what a [`Pipeline`](super::Pipeline) allocates for a
//! frame (its decoded images, every scratch buffer and the result) from the image size
//! and the parameters alone. The pipeline refuses a frame over its
//! [`FrameLimits::max_frame_bytes`] before decoding it: an allocation failure aborts the
//! process, which no `catch_unwind` stops, so the budget must hold before the memory is
//! asked for. `server/core/tests/frame_memory.rs` checks the bound against the allocator's own
//! count of the peak, for stereo and disparity frames, 4 and 8 paths, small patches and
//! model memory.
//!
//! Scratch buffers keep their size between frames (a warm pipeline allocates little), but
//! only up to [`KEEP_SCRATCH_BYTES`]: after a frame whose bound is over it, the pipeline
//! frees them, so one large frame does not hold its memory for good.

use farsight_proto::{FEATURE_COUNT, Memory, Params};

use super::svm::CACHE_BYTES;

/// What a frame may cost a pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLimits {
    /// Most pixels of one image (`PixelError::TooLarge` above).
    pub max_pixels: u64,
    /// Most bytes of working memory one frame may need ([`frame_bytes`];
    /// `FrameError::OverBudget` above).
    pub max_frame_bytes: u64,
}

/// Default [`FrameLimits::max_frame_bytes`]: 2 GiB, which a 1920x1080 stereo pair at the
/// largest disparity range fits with 4 paths (about 1.2 GiB) but not with 8 (2.3 GiB).
pub const DEFAULT_MAX_FRAME_BYTES: u64 = 2 << 30;

/// Scratch bytes a pipeline keeps for the next frame: a default-sized KITTI frame
/// (1242x375, 128 disparities: a bound of 129 MiB) stays warm, a larger one is freed after
/// use.
pub const KEEP_SCRATCH_BYTES: u64 = 256 << 20;

impl Default for FrameLimits {
    fn default() -> Self {
        FrameLimits {
            max_pixels: farsight_proto::pixels::DEFAULT_MAX_PIXELS,
            max_frame_bytes: DEFAULT_MAX_FRAME_BYTES,
        }
    }
}

/// Whether the frame carries a stereo pair (to be matched) or its disparity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// Left and right images: the matcher runs.
    Stereo,
    /// An image and its disparity map.
    Disparity,
}

/// An upper bound of the bytes the pipeline allocates for a `width x height` frame with
/// `params` (the frame's overrides applied): the sum of the terms below, each the size of
/// buffers that can be alive at once.
pub fn frame_bytes(width: u32, height: u32, input: Input, params: &Params) -> u64 {
    let (w, h) = (width as u64, height as u64);
    let n = w * h;
    let ps = params.patch_size.max(1) as u64;
    let patches = w.div_ceil(ps) * h.div_ceil(ps);
    // The robust profile's class cap keeps at most `max_class_patches` of each class.
    let class_cap = if params.robust() && params.max_class_patches > 0 {
        2 * u64::from(params.max_class_patches)
    } else {
        u64::MAX
    };
    let training = (params.max_training_patches as u64)
        .min(class_cap)
        .min(patches);
    let row = 4 * FEATURE_COUNT as u64;
    // Decoded images: RGB planes and a decoder's intermediate one (grey or RGBA files are
    // converted), or the image, a 16-bit disparity file and its f32 map.
    let images = match input {
        Input::Stereo => 10 * n,
        Input::Disparity => 14 * n,
    };
    let stereo = match input {
        Input::Stereo => {
            // The match runs at `stereo_scale` (half size: the halved pair and its
            // disparity besides), over the search padded to whole vectors.
            let scale = u64::from(params.stereo_scale());
            let (mw, mh) = (w.div_ceil(scale), h.div_ceil(scale));
            let mn = mw * mh;
            let sgm = crate::stereo::SgmParams::from_params(params);
            let searched = if scale == 1 {
                sgm.max_disparity
            } else {
                crate::stereo::scale::halved(&sgm).max_disparity
            };
            let d = crate::stereo::padded_disparities(searched) as u64;
            let path_bytes = if params.sgm_directions == 4 { 1 } else { 2 };
            let halved = if scale == 1 { 0 } else { 2 * mn + 4 * mn };
            // Grey pair; census codes, right-image bit planes, speckle regions; the
            // volume of upward paths; the cost, sum and path rows (two rows of each).
            2 * n
                + halved
                + 8 * mn
                + 4 * (mn + mh * d)
                + 9 * mn
                + path_bytes * mn * d
                + 18 * mw * d
                + 32 * mw
        }
        Input::Disparity => 0,
    };
    // Disparity map; ground points (near field and its sample, frame-wide subset);
    // labels and their scores; the mask; colour planes, the Gabor pyramid and the patch
    // statistics of the features stage.
    let per_pixel = 4 * n + 25 * n + 5 * n + n + 48 * n;
    let memory = params.memory != Memory::None;
    // Every patch's features (and unscaled and recalled copies with model memory), its
    // decision (and the result's copy), its code; the past models' decisions.
    let per_patch = patches
        * (row * if memory { 3 } else { 1 }
            + 9
            + if memory {
                4 * params.memory_k as u64
            } else {
                0
            });
    // Training rows, labels and patches, the solver's copy, its state and the model's
    // support vectors, and the kernel row cache.
    let per_training =
        training * (3 * row + 64) + (4 * training * training).min(CACHE_BYTES as u64);
    let (cols, rows) = params.costmap_cells();
    let costmap = if params.costmap_enabled {
        3 * cols as u64 * rows as u64 + 16 * ps * ps
    } else {
        0
    };
    images + stereo + per_pixel + per_patch + per_training + costmap + SLACK
}

/// Fixed allocations whatever the size: tables, small vectors, the result's names.
const SLACK: u64 = 1 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_grows_with_what_the_client_chooses() {
        let base = Params::default();
        let at = |params: &Params| frame_bytes(1242, 375, Input::Stereo, params);
        let mut eight = base.clone();
        eight.sgm_directions = 8;
        assert!(at(&eight) > at(&base));
        let mut small_patches = base.clone();
        small_patches.patch_size = 4;
        assert!(at(&small_patches) > at(&base));
        assert!(frame_bytes(1242, 375, Input::Disparity, &base) < at(&base));
    }

    #[test]
    fn the_default_budget_takes_a_kitti_frame_and_refuses_the_filed_one() {
        let params = Params::default();
        assert!(frame_bytes(1242, 375, Input::Stereo, &params) < KEEP_SCRATCH_BYTES);
        // Issue 13: a 4096x4096 pair at 256 disparities and 8 paths took 9 GB.
        let mut filed = params.clone();
        filed.max_disparity = 256;
        filed.sgm_directions = 8;
        assert!(frame_bytes(4096, 4096, Input::Stereo, &filed) > DEFAULT_MAX_FRAME_BYTES);
    }
}
