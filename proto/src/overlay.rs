//! A label mask drawn over its image, for people: the replay's figures, the server's
//! live page and its recordings all tint pixels here, so they agree on the colours.
//!
//! Ground (traversable) pixels are blended half-way to [`GROUND_TINT`] (green), obstacle
//! pixels to [`OBSTACLE_TINT`] (red); unknown pixels are kept as they are
//! ([`Unknown::Clear`]) or dimmed to half ([`Unknown::Dim`]).
//!
//! ```
//! use farsight_proto::overlay::{Unknown, tint_mask};
//! use farsight_proto::{GROUND, OBSTACLE, UNKNOWN};
//!
//! let rgb = [100, 100, 100, 100, 100, 100, 100, 100, 100];
//! let mut out = Vec::new();
//! tint_mask(&rgb, &[GROUND, OBSTACLE, UNKNOWN], Unknown::Clear, &mut out);
//! assert_eq!(out, [50, 150, 50, 165, 50, 50, 100, 100, 100]);
//! ```

use crate::labels::{GROUND, OBSTACLE};

/// The colour ground pixels are blended towards.
pub const GROUND_TINT: [u8; 3] = [0, 200, 0];
/// The colour obstacle pixels are blended towards.
pub const OBSTACLE_TINT: [u8; 3] = [230, 0, 0];

/// How pixels of unknown label are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unknown {
    /// As they are in the image.
    Clear,
    /// At half brightness.
    Dim,
}

/// Blends `tint` over the RGB pixel `rgb` at half strength.
pub fn blend(rgb: &[u8], tint: [u8; 3]) -> [u8; 3] {
    [0, 1, 2].map(|c| ((rgb[c] as u16 + tint[c] as u16) / 2) as u8)
}

/// Writes into `out` (cleared first) the RGB pixels of `rgb` with `mask`'s label codes
/// drawn over them, one code per pixel; pixels past the end of `mask` are left as they are.
pub fn tint_mask(rgb: &[u8], mask: &[u8], unknown: Unknown, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(rgb.len());
    let codes = mask
        .iter()
        .copied()
        .map(Some)
        .chain(std::iter::repeat(None));
    for (px, code) in rgb.chunks_exact(3).zip(codes) {
        out.extend_from_slice(&match (code, unknown) {
            (Some(GROUND), _) => blend(px, GROUND_TINT),
            (Some(OBSTACLE), _) => blend(px, OBSTACLE_TINT),
            (Some(_), Unknown::Dim) => [px[0] / 2, px[1] / 2, px[2] / 2],
            _ => [px[0], px[1], px[2]],
        });
    }
}
