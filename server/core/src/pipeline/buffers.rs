//! Plain buffer views shared by the stages.
//!
//! Every image-shaped buffer is row-major, top row first: pixel `(x, y)` (x = column
//! `u`, y = row `v`) of a `width`-wide image is element `y * width + x`, times the channel
//! count. For a 3x2 RGB image, `data[3 * (1 * 3 + 2) + 1]` is the green byte of pixel
//! `(2, 1)`.

/// A borrowed 8-bit RGB image: `data.len() == width * height * 3`.
#[derive(Debug, Clone, Copy)]
pub struct Rgb8<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `R G B` bytes per pixel, row-major.
    pub data: &'a [u8],
}

/// The grid of non-overlapping square patches covering an image. Patches in the last
/// column and row are partial when the size does not divide the image: they cover only
/// the pixels that exist.
///
/// ```
/// use farsight_core::pipeline::PatchGrid;
/// let g = PatchGrid::new(25, 12, 10);
/// assert_eq!((g.patches_x, g.patches_y, g.len()), (3, 2, 6));
/// assert_eq!(g.patch_rect(2, 1), (20, 10, 5, 2)); // x0, y0, width, height
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchGrid {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Patch side in pixels.
    pub patch_size: usize,
    /// Patch columns, `ceil(width / patch_size)`.
    pub patches_x: usize,
    /// Patch rows, `ceil(height / patch_size)`.
    pub patches_y: usize,
}

impl PatchGrid {
    /// The grid for a `width x height` image with `patch_size` patches.
    pub fn new(width: usize, height: usize, patch_size: usize) -> Self {
        assert!(patch_size > 0, "patch size must be positive");
        PatchGrid {
            width,
            height,
            patch_size,
            patches_x: width.div_ceil(patch_size),
            patches_y: height.div_ceil(patch_size),
        }
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.patches_x * self.patches_y
    }

    /// True when the image is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(x0, y0, w, h)` of patch `(px, py)`, clipped to the image.
    pub fn patch_rect(&self, px: usize, py: usize) -> (usize, usize, usize, usize) {
        let x0 = px * self.patch_size;
        let y0 = py * self.patch_size;
        (
            x0,
            y0,
            self.patch_size.min(self.width - x0),
            self.patch_size.min(self.height - y0),
        )
    }
}
