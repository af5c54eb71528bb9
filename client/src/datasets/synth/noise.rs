//! Deterministic hash noise: lattice value noise, band-limited fractal sums and per-pixel
//! Gaussian samples, all pure functions of their coordinates and a seed (so rendering can run
//! in any order, on any thread, and give the same bytes).

/// SplitMix64 finaliser: a cheap, well-mixed 64-bit hash.
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of three integer coordinates under a seed.
pub(crate) fn hash3(x: i64, y: i64, z: i64, seed: u64) -> u64 {
    let h = mix64(seed ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let h = mix64(h ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    mix64(h ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9))
}

/// A uniform sample in `[0, 1)` from a hash.
pub(crate) fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal sample from two hashes (Box-Muller).
pub(crate) fn gaussian(h: u64) -> f64 {
    let u1 = unit(h).max(1e-12);
    let u2 = unit(mix64(h));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Lattice value in `[0, 1)` of value noise: a cheap 32-bit integer hash (the
/// "lowbias32" mixer), much faster than [`hash3`] and good enough for textures.
fn lattice(x: i64, y: i64, z: i64, seed: u64) -> f64 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F)
        ^ (seed as u32)
        ^ ((seed >> 32) as u32).wrapping_mul(0x9E37_79B9);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    h as f64 * (1.0 / 4_294_967_296.0)
}

/// `x.floor()` as an integer, without the libm call `f64::floor` becomes on baseline x86-64.
fn floor_int(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Quintic fade: C2-continuous interpolation weight. Its slope is at most 1.875.
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Largest gradient magnitude of [`value2`] per unit of its input (quintic fade slope 1.875,
/// along both axes).
pub(crate) const VALUE2_MAX_SLOPE: f64 = 1.875 * std::f64::consts::SQRT_2;

/// 2-D value noise in `[0, 1]`.
pub(crate) fn value2(x: f64, y: f64, seed: u64) -> f64 {
    let (xi, yi) = (floor_int(x), floor_int(y));
    let (tx, ty) = (fade(x - xi as f64), fade(y - yi as f64));
    let c = |dx: i64, dy: i64| lattice(xi + dx, yi + dy, 0, seed);
    lerp(lerp(c(0, 0), c(1, 0), tx), lerp(c(0, 1), c(1, 1), tx), ty)
}

/// 3-D value noise in `[0, 1]`.
pub(crate) fn value3(x: f64, y: f64, z: f64, seed: u64) -> f64 {
    let (xi, yi, zi) = (floor_int(x), floor_int(y), floor_int(z));
    let (tx, ty, tz) = (
        fade(x - xi as f64),
        fade(y - yi as f64),
        fade(z - zi as f64),
    );
    let c = |dx: i64, dy: i64, dz: i64| lattice(xi + dx, yi + dy, zi + dz, seed);
    let plane = |dz: i64| {
        lerp(
            lerp(c(0, 0, dz), c(1, 0, dz), tx),
            lerp(c(0, 1, dz), c(1, 1, dz), tx),
            ty,
        )
    };
    lerp(plane(0), plane(1), tz)
}

/// Weight of an octave of spatial frequency `freq` (cycles per metre) seen through a pixel
/// footprint of `footprint` metres: 1 when well resolved, fading to 0 as it nears the
/// footprint's Nyquist limit. This is the renderer's "mip-mapping": fine texture detail
/// averages out with range, so appearance changes with distance.
fn octave_weight(freq: f64, footprint: f64) -> f64 {
    let x = freq * footprint;
    let t = ((x - 0.25) / (0.6 - 0.25)).clamp(0.0, 1.0);
    1.0 - t * t * (3.0 - 2.0 * t)
}

/// Band-limited fractal sum of 2-D value noise, in `[0, 1]` with mean 0.5: `octaves` octaves
/// from `freq` cycles/m, each twice the last and `gain` times as strong. Octaves finer than
/// the footprint are replaced by their mean.
pub(crate) fn fbm2(
    x: f64,
    y: f64,
    freq: f64,
    octaves: u32,
    gain: f64,
    footprint: f64,
    seed: u64,
) -> f64 {
    let (mut sum, mut norm, mut f, mut a) = (0.0, 0.0, freq, 1.0);
    for k in 0..octaves {
        let w = octave_weight(f, footprint);
        let n = if w > 0.0 {
            value2(x * f, y * f, seed.wrapping_add(k as u64))
        } else {
            0.5
        };
        sum += a * (0.5 + w * (n - 0.5));
        norm += a;
        f *= 2.0;
        a *= gain;
    }
    sum / norm
}

/// Band-limited fractal sum of 3-D value noise, as [`fbm2`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn fbm3(
    x: f64,
    y: f64,
    z: f64,
    freq: f64,
    octaves: u32,
    gain: f64,
    footprint: f64,
    seed: u64,
) -> f64 {
    let (mut sum, mut norm, mut f, mut a) = (0.0, 0.0, freq, 1.0);
    for k in 0..octaves {
        let w = octave_weight(f, footprint);
        let n = if w > 0.0 {
            value3(x * f, y * f, z * f, seed.wrapping_add(k as u64))
        } else {
            0.5
        };
        sum += a * (0.5 + w * (n - 0.5));
        norm += a;
        f *= 2.0;
        a *= gain;
    }
    sum / norm
}

/// Stretches a fractal sum's spread about its mean 0.5 by `gain`, clamped to `[0, 1]`
/// (a sum of several octaves has a small spread; textures want contrast).
pub(crate) fn contrast(n: f64, gain: f64) -> f64 {
    (0.5 + (n - 0.5) * gain).clamp(0.0, 1.0)
}

/// Hermite smoothstep of `x` between `e0` and `e1` (either order).
pub(crate) fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_bounded_continuous_and_seeded() {
        let mut prev = value2(0.0, 0.3, 7);
        for i in 1..2000 {
            let x = i as f64 * 0.001;
            let v = value2(x, 0.3, 7);
            assert!((0.0..=1.0).contains(&v));
            assert!((v - prev).abs() <= VALUE2_MAX_SLOPE * 0.001 + 1e-9);
            prev = v;
        }
        assert_ne!(value2(0.5, 0.5, 1), value2(0.5, 0.5, 2));
    }

    #[test]
    fn fine_octaves_fade_to_their_mean_with_range() {
        let spread = |footprint: f64| {
            let vals: Vec<f64> = (0..500)
                .map(|i| fbm2(i as f64 * 0.37, 1.3, 8.0, 4, 0.6, footprint, 3))
                .collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64
        };
        assert!(spread(0.001) > 4.0 * spread(0.2));
        assert_eq!(fbm2(3.0, 4.0, 8.0, 4, 0.6, 10.0, 3), 0.5);
    }

    #[test]
    fn gaussian_samples_have_unit_spread() {
        let xs: Vec<f64> = (0..20_000).map(|i| gaussian(hash3(i, 0, 0, 9))).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }
}
