//! `farsight-server disparity LEFT RIGHT -o OUT.png`: one rectified pair through the matcher.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use farsight_core::stereo::aggregate::{Isa, IsaLevel};
use farsight_core::stereo::{SgmMatcher, SgmParams, rgb_to_grey};

use super::ParamArgs;

/// Arguments of `disparity`.
#[derive(Debug, Clone, Args)]
pub struct DisparityArgs {
    /// Left (reference) image, any PNG or JPEG; colour is converted to grey.
    pub left: PathBuf,
    /// Right image, same size.
    pub right: PathBuf,
    /// Output: 16-bit grey PNG, value = disparity x 256, 0 = invalid.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Disparities searched, 0..N (a multiple of 16 up to 256; default: the `max_disparity`
    /// parameter).
    #[arg(long = "max-disp")]
    pub max_disp: Option<u32>,
    /// Print timing and density as JSON on standard output (`median_cpu_ms`: the matcher's
    /// thread CPU time, with one thread on Linux).
    #[arg(long)]
    pub json: bool,
    /// Run the matcher this many times and report the median time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeat: u32,
    /// Threads (bands), at most 256; 0 = every core.
    #[arg(long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
    /// Match at full size (1, default) or at half size each way (2: the cycle's match under
    /// the robust profile, `sgm_scale`), the disparity then brought back to full size.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    pub scale: u32,
    /// Kernels: the best this CPU has, AVX2 at most, or the scalar reference.
    #[arg(long, value_enum, default_value_t = Kernels::Best)]
    pub kernels: Kernels,
    /// Matcher parameters (`--set sgm_p2=96` ...).
    #[command(flatten)]
    pub params: ParamArgs,
}

/// The `--kernels` choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kernels {
    /// The fastest set the CPU supports.
    Best,
    /// AVX2 even where AVX-512 is available.
    Avx2,
    /// The plain scalar reference.
    Scalar,
}

/// Reads both images, matches them and writes the disparity PNG.
pub fn run(args: &DisparityArgs) -> anyhow::Result<()> {
    let mut params = args.params.params()?;
    if let Some(max_disp) = args.max_disp {
        params.set("max_disparity", &max_disp.to_string())?;
    }
    let sgm = SgmParams::from_params(&params);
    let (width, height, left) = read_grey(&args.left)?;
    let (rw, rh, right) = read_grey(&args.right)?;
    anyhow::ensure!(
        (rw, rh) == (width, height),
        "{} is {rw}x{rh} but {} is {width}x{height}",
        args.right.display(),
        args.left.display()
    );

    let mut matcher = SgmMatcher::with_isa(match args.kernels {
        Kernels::Best => Isa::detect(),
        Kernels::Avx2 => Isa::at_most(IsaLevel::Avx2),
        Kernels::Scalar => Isa::scalar(),
    });
    let threads = if args.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        args.threads
    };
    matcher.set_threads(threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting threads")?;
    let mut disparity = Vec::new();
    let mut times_ms = Vec::with_capacity(args.repeat as usize);
    let mut cpu_ms = Vec::with_capacity(args.repeat as usize);
    for _ in 0..args.repeat {
        let start = Instant::now();
        // Timed on the pool thread that runs the matcher (the only one with one thread).
        let cpu = pool.install(|| {
            let before = thread_cpu_ns();
            matcher.compute_at_scale(
                &sgm,
                args.scale,
                &left,
                &right,
                width,
                height,
                &mut disparity,
            )?;
            anyhow::Ok(
                before
                    .zip(thread_cpu_ns())
                    .map(|(b, a)| (a - b) as f64 / 1e6),
            )
        })?;
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        cpu_ms.extend(cpu);
    }
    cpu_ms.sort_by(f64::total_cmp);
    times_ms.sort_by(f64::total_cmp);

    // The PNG's 0 means invalid, so a valid zero disparity (a point at infinity) is written
    // as the smallest step instead, 1/256 px.
    for d in &mut disparity {
        if *d == 0.0 {
            *d = 1.0 / farsight_proto::pixels::DISPARITY_PNG_SCALE;
        }
    }
    let png = farsight_proto::pixels::encode_disparity_png(width, height, &disparity);
    std::fs::write(&args.output, png)
        .with_context(|| format!("writing {}", args.output.display()))?;
    if args.json {
        let valid = disparity.iter().filter(|d| d.is_finite()).count();
        let report = serde_json::json!({
            "width": width,
            "height": height,
            "max_disparity": sgm.max_disparity,
            "scale": args.scale,
            "threads": threads,
            "isa": format!("{:?}", matcher.isa().level()),
            "runs": args.repeat,
            "median_ms": times_ms[times_ms.len() / 2],
            "min_ms": times_ms[0],
            "median_cpu_ms": (threads == 1).then(|| cpu_ms.get(cpu_ms.len() / 2)).flatten(),
            "density": valid as f64 / disparity.len() as f64,
            "buffer_bytes": matcher.buffer_bytes(),
        });
        super::print_stdout(&format!("{report}\n"))?;
    }
    Ok(())
}

/// CPU time of the calling thread in nanoseconds, from Linux's `/proc/thread-self/schedstat`
/// (None elsewhere). On a shared machine this is a steadier speed measure than wall time;
/// std has no thread CPU clock and one number does not justify a `libc` dependency.
fn thread_cpu_ns() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    stat.split_whitespace().next()?.parse().ok()
}

/// An image file as 8-bit grey.
fn read_grey(path: &Path) -> anyhow::Result<(usize, usize, Vec<u8>)> {
    let image = image::open(path).with_context(|| format!("reading {}", path.display()))?;
    let rgb = image.to_rgb8();
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    let mut grey = Vec::new();
    rgb_to_grey(rgb.as_raw(), &mut grey);
    Ok((width, height, grey))
}

/// Most threads `--threads` may ask for.
pub const MAX_THREADS: usize = 256;

fn parse_threads(text: &str) -> Result<usize, String> {
    let n: usize = text.parse().map_err(|e| format!("{e}"))?;
    if n > MAX_THREADS {
        return Err(format!("at most {MAX_THREADS} threads"));
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TSUKUBA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/stereo/middlebury/tsukuba/"
    );

    fn args(left: &str, right: &str, output: PathBuf) -> DisparityArgs {
        DisparityArgs {
            left: left.into(),
            right: right.into(),
            output,
            max_disp: Some(64),
            json: false,
            repeat: 1,
            threads: 1,
            scale: 1,
            kernels: Kernels::Best,
            params: ParamArgs::default(),
        }
    }

    #[test]
    fn writes_a_16_bit_disparity_png() {
        let out =
            std::env::temp_dir().join(format!("farsight-disparity-{}.png", std::process::id()));
        run(&args(
            &format!("{TSUKUBA}im3.png"),
            &format!("{TSUKUBA}im4.png"),
            out.clone(),
        ))
        .unwrap();
        let png = image::open(&out).unwrap().to_luma16();
        std::fs::remove_file(&out).unwrap();
        assert_eq!((png.width(), png.height()), (384, 288));
        // Tsukuba's disparities lie in 0..16 px: the centre is valid and in range.
        let centre = f32::from(png.get_pixel(192, 144)[0]) / 256.0;
        assert!(centre > 0.0 && centre < 16.0, "{centre}");
    }

    /// `--scale 2` matches at half size and writes the full-size map, close to the
    /// full-size match where both find the surface.
    #[test]
    fn half_size_writes_a_full_size_map() {
        let out = |name: &str| {
            std::env::temp_dir().join(format!(
                "farsight-disparity-{name}-{}.png",
                std::process::id()
            ))
        };
        let (full, half) = (out("full"), out("half"));
        let (left, right) = (format!("{TSUKUBA}im3.png"), format!("{TSUKUBA}im4.png"));
        run(&args(&left, &right, full.clone())).unwrap();
        run(&DisparityArgs {
            scale: 2,
            ..args(&left, &right, half.clone())
        })
        .unwrap();
        let read = |p: &PathBuf| {
            let png = image::open(p).unwrap().to_luma16();
            std::fs::remove_file(p).unwrap();
            png
        };
        let (full, half) = (read(&full), read(&half));
        assert_eq!(half.dimensions(), full.dimensions());
        let (mut both, mut close) = (0, 0);
        for (a, b) in full.pixels().zip(half.pixels()) {
            if a[0] > 0 && b[0] > 0 {
                both += 1;
                close += usize::from((f32::from(a[0]) - f32::from(b[0])).abs() <= 2.0 * 256.0);
            }
        }
        assert!(both > full.len() / 2, "{both} pixels valid in both");
        assert!(close * 10 > both * 8, "{close} of {both} within 2 px");
    }

    #[test]
    fn a_missing_file_is_named_in_the_error() {
        let err = run(&args(
            "/nonexistent/left.png",
            &format!("{TSUKUBA}im4.png"),
            "/tmp/unused.png".into(),
        ))
        .unwrap_err();
        assert!(
            format!("{err:#}").contains("/nonexistent/left.png"),
            "{err:#}"
        );
        let err = run(&DisparityArgs {
            max_disp: Some(40),
            ..args(
                &format!("{TSUKUBA}im3.png"),
                &format!("{TSUKUBA}im4.png"),
                "/tmp/unused.png".into(),
            )
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("max_disparity"), "{err:#}");
    }

    #[test]
    fn threads_have_a_ceiling() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            args: DisparityArgs,
        }
        let parse = |threads: &str| {
            Cli::try_parse_from(["x", "l.png", "r.png", "-o", "o.png", "--threads", threads])
        };
        assert_eq!(parse("256").unwrap().args.threads, 256);
        assert!(parse("100000").is_err());
    }
}
