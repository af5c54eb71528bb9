//! Rectified stereo pair -> disparity by semi-global matching (Hirschmüller 2008).
//!
//! The matcher works on 8-bit grey images (colour goes through [`rgb_to_grey`] first):
//!
//! 1. **Cost**: Hamming distance of 7x5 centre-symmetric census codes ([`census`]).
//! 2. **Aggregation** along 4 paths (left, right, up, down) or 8 (plus the diagonals), in
//!    saturating `u8` arithmetic ([`aggregate`]), P2 shrinking where the grey level jumps
//!    between neighbours along the path (an edge is where disparity may jump).
//! 3. **Selection**: winner-takes-all, uniqueness test, left-right check against the right
//!    image's winners of the same costs, parabola sub-pixel refinement ([`select`]).
//! 4. An optional **speckle filter** ([`speckle`]). Rejected pixels are NaN.
//!
//! Kernels: every hot loop has a plain scalar reference and AVX2 / AVX-512 (F + BW)
//! versions picked at run time. The kernel set is an [`aggregate::Isa`] token, which only
//! run-time detection makes, so no safe function here can run instructions the CPU lacks;
//! tests check that every set this CPU runs gives bit-identical disparities, and print
//! which sets they compared.
//!
//! Memory stays bounded by streaming: a bottom-up sweep writes the upward path's costs
//! (4 paths: one `u8` volume) or the upward paths' sums (8 paths: one `u16` volume), then a
//! top-down sweep adds the other paths row by row and decides each row at once. Every
//! buffer lives in the matcher and is reused; nothing is allocated per pixel, and nothing
//! per frame once the buffers have grown to the frame size ([`SgmMatcher::buffer_bytes`]).
//!
//! Threads: the frame is cut into horizontal bands, one per thread of rayon's current pool
//! (or [`SgmMatcher::set_threads`]), each band swept on its own with [`BAND_OVERLAP`] extra
//! rows above and below so that vertical paths arrive with history at the seams. The result
//! therefore depends slightly on the band count, never on scheduling.

pub mod aggregate;
pub mod census;
pub mod scale;
pub mod select;
pub mod speckle;

use aggregate::Isa;
use census::CENSUS_BITS;
use rayon::prelude::*;
use select::Selection;
use speckle::SpeckleScratch;

/// Extra rows swept above and below each band when a frame is split between threads.
pub const BAND_OVERLAP: usize = 24;

/// Fewest output rows a band gets; smaller frames use fewer bands.
const MIN_BAND_ROWS: usize = 32;

/// The kernels work on whole vectors of 32 disparities: a search range that is not a
/// multiple of 32 is padded up to one ([`padded_disparities`]).
const DISPARITY_LANES: usize = 32;

/// Matching cost of a padding disparity: the `u8` ceiling, at which every path cost
/// saturates, so that a padding disparity never lowers a neighbour's cost or a path's
/// minimum and never wins. Padded, the search gives exactly the unpadded one's results.
const PADDING_COST: u8 = u8::MAX;

/// Disparities the kernels run for a search of `max_disparity`: the next multiple of
/// [`DISPARITY_LANES`].
pub fn padded_disparities(max_disparity: usize) -> usize {
    max_disparity.next_multiple_of(DISPARITY_LANES)
}

/// Largest P2: census costs (`<= CENSUS_BITS`) plus P2 must fit the `u8` path costs.
pub const MAX_P2: u32 = farsight_proto::SGM_P2_MAX;
const _: () = assert!(
    MAX_P2 == 255 - CENSUS_BITS as u32,
    "proto's SGM_P2_MAX is stale"
);

/// Matcher parameters (from `Params`' `max_disparity` and `sgm_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmParams {
    /// Disparities searched: 0..max_disparity; a multiple of 16 in 16..=256.
    pub max_disparity: usize,
    /// Small-change penalty (census cost units, 0..=`CENSUS_BITS` per pixel).
    pub p1: u32,
    /// Large-change penalty, `p1..=`[`MAX_P2`]; shrunk at grey-level edges.
    pub p2: u32,
    /// 4 or 8 paths.
    pub directions: usize,
    /// Uniqueness margin, percent (0 = off): the best summed cost must beat every
    /// disparity more than one away from it by this margin.
    pub uniqueness: u32,
    /// Left-right tolerance, pixels (`>= max_disparity` turns the check off).
    pub lr_max_diff: u32,
    /// Speckle filter region size (0 = off).
    pub speckle_size: usize,
    /// Speckle filter disparity range.
    pub speckle_range: f32,
}

impl SgmParams {
    /// The matcher's parameters from the service's.
    pub fn from_params(params: &farsight_proto::Params) -> Self {
        SgmParams {
            max_disparity: params.max_disparity as usize,
            p1: params.sgm_p1,
            p2: params.sgm_p2,
            directions: params.sgm_directions as usize,
            uniqueness: params.sgm_uniqueness,
            lr_max_diff: params.sgm_lr_max_diff,
            speckle_size: params.sgm_speckle_size as usize,
            speckle_range: params.sgm_speckle_range,
        }
    }

    /// Checks the ranges the matcher relies on: the rules of
    /// [`farsight_proto::Params::validate_stereo`], the one source of truth that the
    /// service's parameter validation (and so its start-up check) applies too.
    pub fn validate(&self) -> Result<(), StereoError> {
        let too_large = |name: &str| StereoError::Params(format!("{name} out of range"));
        let params = farsight_proto::Params {
            max_disparity: u32::try_from(self.max_disparity)
                .map_err(|_| too_large("max_disparity"))?,
            sgm_p1: self.p1,
            sgm_p2: self.p2,
            sgm_directions: u32::try_from(self.directions)
                .map_err(|_| too_large("sgm_directions"))?,
            sgm_uniqueness: self.uniqueness,
            sgm_lr_max_diff: self.lr_max_diff,
            sgm_speckle_size: u32::try_from(self.speckle_size)
                .map_err(|_| too_large("sgm_speckle_size"))?,
            sgm_speckle_range: self.speckle_range,
            ..farsight_proto::Params::default()
        };
        params
            .validate_stereo()
            .map_err(|e| StereoError::Params(e.to_string()))
    }
}

/// Why a pair could not be matched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StereoError {
    /// A parameter is out of the matcher's range.
    #[error("stereo parameters: {0}")]
    Params(String),
    /// An image buffer does not hold `width * height` pixels, or the frame is empty.
    #[error("{image} image holds {got} bytes, {width}x{height} needs {expected}")]
    ImageSize {
        /// `left` or `right`.
        image: &'static str,
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Bytes given.
        got: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// Width or height is zero.
    #[error("empty image {width}x{height}")]
    Empty {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
    },
}

/// A semi-global matcher that keeps its buffers between frames.
#[derive(Debug)]
pub struct SgmMatcher {
    isa: Isa,
    threads: usize,
    bands: Vec<BandWorker>,
    speckle: SpeckleScratch,
    half: HalfScratch,
}

/// The half-size pair and disparity of [`SgmMatcher::compute_at_scale`].
#[derive(Debug, Default)]
struct HalfScratch {
    left: Vec<u8>,
    right: Vec<u8>,
    disparity: Vec<f32>,
}

impl Default for SgmMatcher {
    fn default() -> Self {
        SgmMatcher::with_isa(Isa::detect())
    }
}

impl SgmMatcher {
    /// A matcher using `isa`'s kernels (an [`Isa`] is only made for kernels this CPU
    /// runs: [`Isa::detect`], [`Isa::at_most`], [`Isa::scalar`]).
    pub fn with_isa(isa: Isa) -> Self {
        SgmMatcher {
            isa,
            threads: 0,
            bands: Vec::new(),
            speckle: SpeckleScratch::default(),
            half: HalfScratch::default(),
        }
    }

    /// The kernels in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Splits each frame into `threads` bands run on rayon's current pool; 0 (the default)
    /// means one band per thread of that pool, 1 runs on the calling thread alone.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads;
    }

    /// The bands a frame is split into (0: one per thread of rayon's current pool).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Bytes held in scratch buffers (the matcher's peak working memory after a frame).
    pub fn buffer_bytes(&self) -> usize {
        self.bands
            .iter()
            .map(BandWorker::capacity_bytes)
            .sum::<usize>()
            + self.speckle.capacity_bytes()
            + self.half.left.capacity()
            + self.half.right.capacity()
            + 4 * self.half.disparity.capacity()
            + std::mem::size_of::<Self>()
    }

    /// Computes the disparity of the left grey image into `out` (`width * height`, NaN invalid).
    /// Both images are `width * height` grey bytes, row after row; a size mismatch or a
    /// parameter outside the matcher's range is an error, and `out` is then left unchanged.
    pub fn compute(
        &mut self,
        params: &SgmParams,
        left: &[u8],
        right: &[u8],
        width: usize,
        height: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), StereoError> {
        check_input(params, left, right, width, height)?;
        let expected = width * height;
        out.clear();
        out.resize(expected, f32::NAN);

        let threads = if self.threads == 0 {
            rayon::current_num_threads()
        } else {
            self.threads
        };
        let bands = threads.min(height / MIN_BAND_ROWS).max(1);
        let rows_per_band = height.div_ceil(bands);
        self.bands.resize_with(bands, BandWorker::default);
        let frame = Frame {
            params,
            d_max: padded_disparities(params.max_disparity),
            isa: self.isa,
            left,
            right,
            width,
            height,
            p2_by_step: p2_table(params),
        };
        if bands == 1 {
            self.bands[0].run(&frame, 0..height, out);
        } else {
            out.par_chunks_mut(rows_per_band * width)
                .zip(self.bands.par_iter_mut())
                .enumerate()
                .for_each(|(b, (out_band, worker))| {
                    let start = b * rows_per_band;
                    worker.run(&frame, start..start + out_band.len() / width, out_band);
                });
        }
        speckle::filter_speckles(
            out,
            width,
            params.speckle_size,
            params.speckle_range,
            &mut self.speckle,
        );
        Ok(())
    }
}

impl SgmMatcher {
    /// [`SgmMatcher::compute`] at `scale` 1 (full size) or 2: the pair halved, matched
    /// with [`scale::halved`] parameters, and the disparity brought back to full size
    /// ([`scale`]). Any other scale is a parameter error.
    #[allow(clippy::too_many_arguments)]
    pub fn compute_at_scale(
        &mut self,
        params: &SgmParams,
        scale: u32,
        left: &[u8],
        right: &[u8],
        width: usize,
        height: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), StereoError> {
        match scale {
            1 => self.compute(params, left, right, width, height, out),
            2 => {
                check_input(params, left, right, width, height)?;
                let mut half = std::mem::take(&mut self.half);
                let (half_w, half_h) = scale::halve(left, width, height, &mut half.left);
                scale::halve(right, width, height, &mut half.right);
                let matched = self.compute(
                    &scale::halved(params),
                    &half.left,
                    &half.right,
                    half_w,
                    half_h,
                    &mut half.disparity,
                );
                if matched.is_ok() {
                    scale::double(&half.disparity, half_w, width, height, out);
                }
                self.half = half;
                matched
            }
            _ => Err(StereoError::Params(format!(
                "sgm_scale {scale} is not 1 or 2"
            ))),
        }
    }
}

/// The checks of [`SgmMatcher::compute`] before any work: the parameters' ranges, a
/// non-empty frame, and both images of `width * height` bytes.
fn check_input(
    params: &SgmParams,
    left: &[u8],
    right: &[u8],
    width: usize,
    height: usize,
) -> Result<(), StereoError> {
    params.validate()?;
    if width == 0 || height == 0 {
        return Err(StereoError::Empty { width, height });
    }
    let expected = width * height;
    for (image, buf) in [("left", left), ("right", right)] {
        if buf.len() != expected {
            return Err(StereoError::ImageSize {
                image,
                width,
                height,
                got: buf.len(),
                expected,
            });
        }
    }
    Ok(())
}

/// Converts RGB to 8-bit grey (BT.601 luma).
pub fn rgb_to_grey(rgb: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        rgb.chunks_exact(3)
            .map(|p| ((p[0] as u32 * 77 + p[1] as u32 * 150 + p[2] as u32 * 29 + 128) >> 8) as u8),
    );
}

/// P2 for a step whose grey level changes by `|ΔI|` (the table's index): the full P2 on
/// flat ground, down to P1 + (P2 - P1) / 10 across strong edges (Hirschmüller's P2 / |ΔI|,
/// bounded so that a noisy pixel cannot remove the smoothness term altogether).
fn p2_table(params: &SgmParams) -> [u8; 256] {
    let (p1, p2) = (params.p1 as f32, params.p2 as f32);
    std::array::from_fn(|delta| {
        let scale = 1.0 / (1.0 + delta as f32 / P2_EDGE_SCALE);
        (p1 + (p2 - p1) * scale.max(P2_EDGE_FLOOR)).round() as u8
    })
}

/// Grey-level step at which P2's excess over P1 halves (4 and a floor of 0.1 measured best
/// on the stereo fixtures among 4..32 and 0.1..1).
const P2_EDGE_SCALE: f32 = 4.0;

/// Smallest share of P2's excess over P1 kept at an edge.
const P2_EDGE_FLOOR: f32 = 0.1;

/// What every band of one frame shares.
struct Frame<'a> {
    params: &'a SgmParams,
    /// Disparities per pixel in every buffer: `params.max_disparity` padded to whole
    /// vectors; the padding's costs are [`PADDING_COST`] and it is never selected.
    d_max: usize,
    isa: Isa,
    left: &'a [u8],
    right: &'a [u8],
    width: usize,
    height: usize,
    p2_by_step: [u8; 256],
}

/// A vertical or diagonal path's costs for the previous and the current row.
#[derive(Debug, Default)]
struct PathRows {
    prev: Vec<u8>,
    prev_min: Vec<u8>,
    cur: Vec<u8>,
    cur_min: Vec<u8>,
}

impl PathRows {
    fn resize(&mut self, width: usize, d_max: usize) {
        for (buf, len) in [
            (&mut self.prev, width * d_max),
            (&mut self.cur, width * d_max),
        ] {
            buf.clear();
            buf.resize(len, 0);
        }
        for buf in [&mut self.prev_min, &mut self.cur_min] {
            buf.clear();
            buf.resize(width, 0);
        }
    }

    fn capacity_bytes(&self) -> usize {
        self.prev.capacity()
            + self.cur.capacity()
            + self.prev_min.capacity()
            + self.cur_min.capacity()
    }
}

/// One band's buffers: census codes of its rows, the cost and path rows, the volume of
/// upward path costs or sums, and one row of summed costs.
#[derive(Debug, Default)]
struct BandWorker {
    census_left: Vec<u32>,
    census_right: Vec<u32>,
    right_planes: Vec<u8>,
    cost: Vec<u8>,
    cost_next: Vec<u8>,
    zeros: Vec<u8>,
    paths: [PathRows; 3],
    lines: [[Vec<u8>; 4]; 2],
    volume: Vec<u16>,
    volume_costs: Vec<u8>,
    sum: Vec<u16>,
    sum_next: Vec<u16>,
    winners: Vec<(u16, u16)>,
    right_best: Vec<(u16, u16)>,
}

impl BandWorker {
    fn capacity_bytes(&self) -> usize {
        4 * (self.census_left.capacity() + self.census_right.capacity())
            + self.right_planes.capacity()
            + self.cost.capacity()
            + self.cost_next.capacity()
            + self.zeros.capacity()
            + self
                .paths
                .iter()
                .map(PathRows::capacity_bytes)
                .sum::<usize>()
            + self
                .lines
                .iter()
                .flatten()
                .map(Vec::capacity)
                .sum::<usize>()
            + 2 * (self.volume.capacity() + self.sum.capacity() + self.sum_next.capacity())
            + self.volume_costs.capacity()
            + 4 * (self.winners.capacity() + self.right_best.capacity())
    }

    /// Matches output rows `out_rows` into `out` (those rows only).
    fn run(&mut self, frame: &Frame, out_rows: std::ops::Range<usize>, out: &mut [f32]) {
        let (width, d_max) = (frame.width, frame.d_max);
        let swept = out_rows.start.saturating_sub(BAND_OVERLAP)
            ..(out_rows.end + BAND_OVERLAP).min(frame.height);
        let row_len = width * d_max;
        census::census_rows(
            frame.isa,
            frame.left,
            width,
            frame.height,
            swept.clone(),
            &mut self.census_left,
        );
        census::census_rows(
            frame.isa,
            frame.right,
            width,
            frame.height,
            swept.clone(),
            &mut self.census_right,
        );
        let plane_row = census::PLANES * (width + d_max);
        self.right_planes.clear();
        self.right_planes.resize(swept.len() * plane_row, 0);
        for (codes, planes) in self
            .census_right
            .chunks_exact(width)
            .zip(self.right_planes.chunks_exact_mut(plane_row))
        {
            census::right_planes(codes, d_max, planes);
        }
        for cost in [&mut self.cost, &mut self.cost_next] {
            cost.clear();
            cost.resize(row_len, 0);
        }
        self.zeros.clear();
        self.zeros.resize(d_max, 0);
        for line in self.lines.iter_mut().flatten() {
            line.clear();
            line.resize(d_max, 0);
        }
        // With 4 paths the volume keeps the one upward path's `u8` costs (half the memory
        // traffic of sums); with 8 it keeps the three upward paths' `u16` sums. Neither is
        // cleared: every entry is stored before it is read.
        let four = frame.params.directions == 4;
        if four {
            self.volume_costs.resize(swept.len() * row_len, 0);
        } else {
            self.volume.resize(swept.len() * row_len, 0);
        }
        self.sum.resize(row_len, 0);
        self.sum_next.resize(row_len, 0);
        for buf in [&mut self.winners, &mut self.right_best] {
            buf.clear();
            buf.resize(width, (0, 0));
        }
        // Column offset of the previous pixel along each vertical or diagonal path.
        let offsets: &[isize] = if four { &[0] } else { &[0, -1, 1] };
        for p in &mut self.paths[..offsets.len()] {
            p.resize(width, d_max);
        }

        // Bottom-up sweep: upward paths into the volume.
        for (i, y) in swept.clone().enumerate().rev() {
            cost_row(
                frame,
                &self.census_left,
                &self.right_planes,
                i,
                &mut self.cost,
            );
            let grey = &frame.left[y * width..][..width];
            let grey_prev = (y + 1 < swept.end).then(|| &frame.left[(y + 1) * width..][..width]);
            let rows = Rows {
                cost: &self.cost,
                grey,
                grey_prev,
                zeros: &self.zeros,
            };
            if four {
                // The path's costs go straight into the volume, computed from the row below.
                let path = &mut self.paths[0];
                let (head, below) = self.volume_costs.split_at_mut((i + 1) * row_len);
                let prev: &[u8] = if grey_prev.is_some() {
                    &below[..row_len]
                } else {
                    &[]
                };
                let cur = &mut head[i * row_len..];
                let prev = rows.grey_prev.map(|g| (prev, &path.prev_min[..], g));
                let row = rows.path_row(frame, &mut [], &[]);
                aggregate::vertical_row::<{ aggregate::NONE }>(
                    frame.isa,
                    row,
                    0,
                    prev,
                    cur,
                    &mut path.cur_min,
                );
                std::mem::swap(&mut path.prev_min, &mut path.cur_min);
                continue;
            }
            let sum = &mut self.volume[i * row_len..][..row_len];
            for (k, (path, &dx)) in self.paths.iter_mut().zip(offsets).enumerate() {
                if k == 0 {
                    path.advance::<{ aggregate::STORE }>(frame, &rows, dx, sum, &[]);
                } else {
                    path.advance::<{ aggregate::ADD }>(frame, &rows, dx, sum, &[]);
                }
            }
        }
        // Top-down sweep: downward paths row by row, then the horizontal paths of two rows
        // at once (independent, so interleaved), then decide both rows.
        let sel = Selection {
            d_max,
            searched: frame.params.max_disparity,
            uniqueness: frame.params.uniqueness,
            lr_max_diff: frame.params.lr_max_diff,
        };
        let rows: Vec<(usize, usize)> = swept.clone().enumerate().collect();
        for pair in rows.chunks(2) {
            for (slot, &(i, y)) in pair.iter().enumerate() {
                self.downward_row(frame, &swept, i, y, slot);
            }
            let zeros = &self.zeros;
            let path_row = |y, cost, sum| horizontal_input(frame, y, cost, sum, zeros);
            match *pair {
                [(_, y), (_, y_next)] => aggregate::horizontal_rows(
                    frame.isa,
                    [
                        path_row(y, &self.cost, &mut self.sum),
                        path_row(y_next, &self.cost_next, &mut self.sum_next),
                    ],
                    &mut self.lines,
                ),
                [(_, y)] => aggregate::horizontal_rows(
                    frame.isa,
                    [path_row(y, &self.cost, &mut self.sum)],
                    std::array::from_mut(&mut self.lines[0]),
                ),
                _ => unreachable!("chunks of one or two rows"),
            }
            for (&(_, y), sum) in pair.iter().zip([&mut self.sum, &mut self.sum_next]) {
                if out_rows.contains(&y) {
                    let out_row = &mut out[(y - out_rows.start) * width..][..width];
                    select::select_row(
                        frame.isa,
                        &sel,
                        sum,
                        &mut self.winners,
                        &mut self.right_best,
                        out_row,
                    );
                }
            }
        }
    }

    /// Swept row `i` (image row `y`) of the top-down sweep into cost and sum buffer `slot`
    /// (0 or 1): its matching costs, and its sum of the upward paths (from the volume) and
    /// the downward ones, advanced here by one row.
    fn downward_row(
        &mut self,
        frame: &Frame,
        swept: &std::ops::Range<usize>,
        i: usize,
        y: usize,
        slot: usize,
    ) {
        let width = frame.width;
        let row_len = width * frame.d_max;
        let (cost, sum) = if slot == 0 {
            (&mut self.cost, &mut self.sum)
        } else {
            (&mut self.cost_next, &mut self.sum_next)
        };
        cost_row(frame, &self.census_left, &self.right_planes, i, cost);
        let rows = Rows {
            cost,
            grey: &frame.left[y * width..][..width],
            grey_prev: (y > swept.start).then(|| &frame.left[(y - 1) * width..][..width]),
            zeros: &self.zeros,
        };
        if frame.params.directions == 4 {
            // The sum starts as the upward path's costs plus the downward path's.
            let upward = &self.volume_costs[i * row_len..][..row_len];
            self.paths[0].advance::<{ aggregate::BASE }>(frame, &rows, 0, sum, upward);
        } else {
            sum.copy_from_slice(&self.volume[i * row_len..][..row_len]);
            for (path, dx) in self.paths.iter_mut().zip([0, -1, 1]) {
                path.advance::<{ aggregate::ADD }>(frame, &rows, dx, sum, &[]);
            }
        }
    }
}

/// The horizontal paths' inputs for image row `y` with matching costs `cost`, adding into
/// `sum`.
fn horizontal_input<'a>(
    frame: &'a Frame,
    y: usize,
    cost: &'a [u8],
    sum: &'a mut [u16],
    zeros: &'a [u8],
) -> aggregate::PathRow<'a> {
    let width = frame.width;
    aggregate::PathRow {
        d_max: frame.d_max,
        p1: frame.params.p1 as u8,
        p2_by_step: &frame.p2_by_step,
        cost,
        grey: &frame.left[y * width..][..width],
        zeros,
        sum,
        base: &[],
    }
}

/// Matching costs of swept row `i` into `cost` (padding disparities at [`PADDING_COST`]).
fn cost_row(frame: &Frame, census_left: &[u32], right_planes: &[u8], i: usize, cost: &mut [u8]) {
    let (width, d_max) = (frame.width, frame.d_max);
    let plane_row = census::PLANES * (width + d_max);
    census::cost_row(
        frame.isa,
        &census_left[i * width..][..width],
        &right_planes[i * plane_row..][..plane_row],
        d_max,
        cost,
    );
    let searched = frame.params.max_disparity;
    if searched < d_max {
        for costs in cost.chunks_exact_mut(d_max) {
            costs[searched..].fill(PADDING_COST);
        }
    }
}

/// The rows a path step reads: costs and grey levels of the current row, grey levels of the
/// previous row along the sweep (`None` on the sweep's first row), and a zero path start.
struct Rows<'a> {
    cost: &'a [u8],
    grey: &'a [u8],
    grey_prev: Option<&'a [u8]>,
    zeros: &'a [u8],
}

impl Rows<'_> {
    /// The step inputs for `frame`, with `sum` and `base` as the step mode needs them.
    fn path_row<'a>(
        &'a self,
        frame: &'a Frame,
        sum: &'a mut [u16],
        base: &'a [u8],
    ) -> aggregate::PathRow<'a> {
        aggregate::PathRow {
            d_max: frame.d_max,
            p1: frame.params.p1 as u8,
            p2_by_step: &frame.p2_by_step,
            cost: self.cost,
            grey: self.grey,
            zeros: self.zeros,
            sum,
            base,
        }
    }
}

impl PathRows {
    /// Advances the path by a row (see [`aggregate::vertical_row`]) and makes the new row
    /// the previous one.
    fn advance<const MODE: u8>(
        &mut self,
        frame: &Frame,
        rows: &Rows,
        dx: isize,
        sum: &mut [u16],
        base: &[u8],
    ) {
        let prev = rows
            .grey_prev
            .map(|g| (&self.prev[..], &self.prev_min[..], g));
        aggregate::vertical_row::<MODE>(
            frame.isa,
            rows.path_row(frame, sum, base),
            dx,
            prev,
            &mut self.cur,
            &mut self.cur_min,
        );
        std::mem::swap(&mut self.prev, &mut self.cur);
        std::mem::swap(&mut self.prev_min, &mut self.cur_min);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> SgmParams {
        SgmParams {
            max_disparity: 32,
            p1: 8,
            p2: 96,
            directions: 8,
            uniqueness: 10,
            lr_max_diff: 1,
            speckle_size: 0,
            speckle_range: 1.0,
        }
    }

    /// A textured pair whose right image is the left one shifted by `shift` pixels.
    fn shifted_pair(width: usize, height: usize, shift: usize) -> (Vec<u8>, Vec<u8>) {
        let texture = |x: usize, y: usize| {
            let h = (x as u32).wrapping_mul(2_654_435_761) ^ (y as u32).wrapping_mul(40_503);
            (h.wrapping_mul(2_246_822_519) >> 24) as u8
        };
        let left = (0..height)
            .flat_map(|y| (0..width).map(move |x| texture(x, y)))
            .collect();
        let right = (0..height)
            .flat_map(|y| (0..width).map(move |x| texture(x + shift, y)))
            .collect();
        (left, right)
    }

    #[test]
    fn recovers_a_constant_shift() {
        let (w, h, shift) = (96, 40, 7);
        let (left, right) = shifted_pair(w, h, shift);
        let mut out = Vec::new();
        for directions in [4, 8] {
            let p = SgmParams {
                directions,
                ..params()
            };
            SgmMatcher::default()
                .compute(&p, &left, &right, w, h, &mut out)
                .unwrap();
            let inner: Vec<f32> = (0..h)
                .flat_map(|y| (40..w).map(move |x| (x, y)))
                .map(|(x, y)| out[y * w + x])
                .collect();
            let good = inner
                .iter()
                .filter(|d| (**d - shift as f32).abs() < 0.5)
                .count();
            assert!(
                good as f32 > 0.95 * inner.len() as f32,
                "{directions} paths: {good} of {}",
                inner.len()
            );
        }
    }

    #[test]
    fn rejects_bad_input() {
        let mut m = SgmMatcher::default();
        let mut out = Vec::new();
        let img = vec![0u8; 64 * 8];
        let err = m
            .compute(&params(), &img, &img[..10], 64, 8, &mut out)
            .unwrap_err();
        assert!(
            matches!(err, StereoError::ImageSize { image: "right", .. }),
            "{err}"
        );
        assert!(matches!(
            m.compute(&params(), &[], &[], 0, 8, &mut out),
            Err(StereoError::Empty { .. })
        ));
        for bad in [
            SgmParams {
                max_disparity: 40,
                ..params()
            },
            SgmParams {
                max_disparity: 512,
                ..params()
            },
            SgmParams {
                p2: 240,
                ..params()
            },
            SgmParams {
                p1: 100,
                ..params()
            },
            SgmParams {
                directions: 5,
                ..params()
            },
            SgmParams {
                uniqueness: 100,
                ..params()
            },
            SgmParams {
                speckle_range: f32::NAN,
                ..params()
            },
        ] {
            assert!(
                matches!(
                    m.compute(&bad, &img, &img, 64, 8, &mut out),
                    Err(StereoError::Params(_))
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn the_matcher_accepts_exactly_what_params_accepts() {
        for (key, values) in [
            (
                "sgm_p2",
                &["1", "8", "237", "238", "239", "300", "4096"][..],
            ),
            ("sgm_uniqueness", &["0", "99", "100"][..]),
            ("max_disparity", &["8", "16", "40", "48", "256", "272"][..]),
            ("sgm_directions", &["4", "5", "8"][..]),
        ] {
            for value in values {
                let text = format!("{key}={value}");
                let set_ok = farsight_proto::Params::default()
                    .apply_assignments([text.as_str()])
                    .is_ok();
                let mut params = farsight_proto::Params::default();
                let value: u32 = value.parse().unwrap();
                match key {
                    "sgm_p2" => params.sgm_p2 = value,
                    "sgm_uniqueness" => params.sgm_uniqueness = value,
                    "max_disparity" => params.max_disparity = value,
                    _ => params.sgm_directions = value,
                }
                let matcher_ok = SgmParams::from_params(&params).validate().is_ok();
                assert_eq!(params.validate().is_ok(), matcher_ok, "{key}={value}");
                assert_eq!(set_ok, matcher_ok, "{key}={value}");
            }
        }
    }

    /// A search padded to whole vectors gives exactly the unpadded search's disparities
    /// (the scalar kernels run any width, so they can run the unpadded one).
    #[test]
    fn padding_the_search_changes_no_disparity() {
        let (w, h) = (160, 48);
        // 46 and 47 sit beside the padding; 52 and 60 lie in it, where the search finds
        // no match and every cost is close to the census ceiling.
        for shift in [3, 46, 47, 52, 60] {
            let (left, right) = shifted_pair(w, h, shift);
            for directions in [4, 8] {
                let p = SgmParams {
                    max_disparity: 48,
                    directions,
                    uniqueness: 10,
                    ..params()
                };
                let mut padded = Vec::new();
                SgmMatcher::with_isa(Isa::scalar())
                    .compute(&p, &left, &right, w, h, &mut padded)
                    .unwrap();
                let frame = Frame {
                    params: &p,
                    d_max: 48,
                    isa: Isa::scalar(),
                    left: &left,
                    right: &right,
                    width: w,
                    height: h,
                    p2_by_step: p2_table(&p),
                };
                let mut unpadded = vec![f32::NAN; w * h];
                BandWorker::default().run(&frame, 0..h, &mut unpadded);
                assert_eq!(padded_disparities(48), 64);
                let same = padded
                    .iter()
                    .zip(&unpadded)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "shift {shift}, {directions} paths");
            }
        }
    }

    /// Where `/proc/cpuinfo` lists AVX-512 F and BW (the development machines), the
    /// AVX-512 kernels are the ones in use, so the comparisons above really run them.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx512_kernels_run_where_the_cpu_has_f_and_bw() {
        let Ok(cpuinfo) = std::fs::read_to_string("/proc/cpuinfo") else {
            return;
        };
        let flags = cpuinfo
            .lines()
            .find(|l| l.starts_with("flags"))
            .unwrap_or_default();
        let has = |flag: &str| flags.split_whitespace().any(|f| f == flag);
        if ["avx512f", "avx512bw", "avx2", "sse4_1"]
            .into_iter()
            .all(has)
        {
            assert_eq!(Isa::detect().level(), aggregate::IsaLevel::Avx512);
        }
        eprintln!("kernels in use: {:?}", Isa::detect());
    }

    #[test]
    fn simd_kernels_match_the_scalar_reference() {
        let (w, h) = (200, 120);
        let (left, right) = shifted_pair(w, h, 5);
        let same = |a: &[f32], b: &[f32]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
        };
        for (max_disparity, directions, uniqueness, threads) in [
            (32, 8, 10, 1),
            (64, 4, 0, 1),
            (128, 8, 5, 2),
            (64, 8, 0, 3),
            (48, 4, 0, 1),
            (80, 8, 10, 2),
        ] {
            let p = SgmParams {
                max_disparity,
                directions,
                uniqueness,
                lr_max_diff: 1,
                ..params()
            };
            let mut reference = SgmMatcher::with_isa(Isa::scalar());
            reference.set_threads(threads);
            let mut want = Vec::new();
            reference
                .compute(&p, &left, &right, w, h, &mut want)
                .unwrap();
            let fast_sets: Vec<Isa> = crate::isa_coverage::fast_sets();
            // Recorded in the test output (`--nocapture`): which kernels were compared.
            eprintln!("matcher: scalar compared with {fast_sets:?}, {p:?}");
            for isa in fast_sets {
                let mut fast = SgmMatcher::with_isa(isa);
                fast.set_threads(threads);
                let mut got = Vec::new();
                fast.compute(&p, &left, &right, w, h, &mut got).unwrap();
                assert!(
                    same(&want, &got),
                    "{:?} differs from scalar: {p:?}, {threads} threads",
                    fast.isa()
                );
            }
        }
    }
}
