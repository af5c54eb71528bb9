//! Speckle filter: drops small connected patches of disparity (as OpenCV's `filterSpeckles`).

/// Scratch of the filter, reused between frames.
#[derive(Debug, Default)]
pub struct SpeckleScratch {
    visited: Vec<bool>,
    region: Vec<u32>,
    stack: Vec<u32>,
}

impl SpeckleScratch {
    /// Bytes held.
    pub fn capacity_bytes(&self) -> usize {
        self.visited.capacity() + 4 * (self.region.capacity() + self.stack.capacity())
    }
}

/// Sets to NaN every 4-connected region of valid pixels smaller than `max_size` pixels,
/// neighbours belonging to one region when their disparities differ by at most `range`.
pub fn filter_speckles(
    disp: &mut [f32],
    width: usize,
    max_size: usize,
    range: f32,
    scratch: &mut SpeckleScratch,
) {
    if max_size == 0 || width == 0 {
        return;
    }
    let height = disp.len() / width;
    let SpeckleScratch {
        visited,
        region,
        stack,
    } = scratch;
    visited.clear();
    visited.resize(disp.len(), false);
    for start in 0..disp.len() {
        if visited[start] || disp[start].is_nan() {
            continue;
        }
        visited[start] = true;
        region.clear();
        stack.clear();
        stack.push(start as u32);
        while let Some(p) = stack.pop() {
            region.push(p);
            let p = p as usize;
            let (x, y) = (p % width, p / width);
            let d = disp[p];
            let mut visit = |q: usize| {
                if !visited[q] && (disp[q] - d).abs() <= range {
                    visited[q] = true;
                    stack.push(q as u32);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < width {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - width);
            }
            if y + 1 < height {
                visit(p + width);
            }
        }
        if region.len() < max_size {
            for &p in region.iter() {
                disp[p as usize] = f32::NAN;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_small_islands_only() {
        // 6x4: a 2-pixel island of 9.0 inside a large region of 1.0, one NaN.
        let mut disp = vec![1.0f32; 24];
        disp[7] = 9.0;
        disp[8] = 9.2;
        disp[20] = f32::NAN;
        let mut scratch = SpeckleScratch::default();
        filter_speckles(&mut disp, 6, 3, 0.5, &mut scratch);
        assert!(disp[7].is_nan() && disp[8].is_nan());
        assert_eq!(disp.iter().filter(|d| d.is_nan()).count(), 3);
        assert_eq!(disp[0], 1.0);
    }
}
