//! Hand labels from what each pixel sees.

use farsight_proto::{OBSTACLE, UNKNOWN};

/// Hand labels like a person would draw: the surface code per pixel (0 ground, 1 obstacle,
/// 2 sky as unknown), with a one-pixel unknown band on each side of every obstacle
/// silhouette, where a labeller cannot tell.
pub(crate) fn hand_labels(surface: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut labels = surface.to_vec();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let here = surface[i] == OBSTACLE;
            let differs = |j: usize| (surface[j] == OBSTACLE) != here;
            let edge = (u > 0 && differs(i - 1))
                || (u + 1 < w && differs(i + 1))
                || (v > 0 && differs(i - w))
                || (v + 1 < h && differs(i + w));
            if edge {
                labels[i] = UNKNOWN;
            }
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use farsight_proto::GROUND;

    use super::*;

    #[test]
    fn silhouettes_get_an_unknown_band_on_both_sides() {
        let (g, o, s) = (GROUND, OBSTACLE, UNKNOWN);
        #[rustfmt::skip]
        let surface = [
            s, s, s, s, s,
            g, o, o, o, g,
            g, o, o, o, g,
            g, o, o, o, g,
            g, g, g, g, g,
        ];
        #[rustfmt::skip]
        let expected = [
            s, s, s, s, s,
            s, s, s, s, s,
            s, s, o, s, s,
            s, s, s, s, s,
            g, s, s, s, g,
        ];
        assert_eq!(hand_labels(&surface, 5, 5), expected);
    }
}
