//! The synthetic road scene of the recording test and the viewer bench (one copy, included
//! by both with `#[path]`): sky above the middle row, a ground plane seen from 1.2 m with
//! a 0.12 m baseline, and a box standing on it.

/// The scene at `w x h` (its box scales with the image): raw RGB and f32 disparity, NaN
/// in the sky.
pub fn box_scene(w: usize, h: usize) -> (Vec<u8>, Vec<f32>) {
    let slope = 0.12f32 / 1.2;
    let horizon = h / 2;
    let (box_x, box_y) = (w * 2 / 5..w * 11 / 20, h * 5 / 8..h * 7 / 8);
    let box_d = slope * (box_y.end - horizon) as f32;
    let (mut rgb, mut disparity) = (Vec::with_capacity(w * h * 3), Vec::with_capacity(w * h));
    for y in 0..h {
        for x in 0..w {
            let noise =
                ((x as u32).wrapping_mul(73_856_093) ^ (y as u32).wrapping_mul(19_349_663)) % 29;
            let noise = noise as u8;
            let (pixel, d) = if box_x.contains(&x) && box_y.contains(&y) {
                ([40 + noise, 110 + noise, 40], box_d)
            } else if y > horizon {
                ([150 + noise, 120 + noise, 80], slope * (y - horizon) as f32)
            } else {
                ([120, 170, 230], f32::NAN)
            };
            rgb.extend_from_slice(&pixel);
            disparity.push(d);
        }
    }
    (rgb, disparity)
}
