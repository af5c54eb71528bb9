//! `farsight-server run-frame`: one learning cycle on files, for inspection and scripts.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use farsight_core::pipeline::{FrameError, Pipeline};
use farsight_core::wire;
use farsight_proto::pixels::{self, DEFAULT_MAX_PIXELS};
use farsight_proto::score::Confusion;
use farsight_proto::{Camera, Frame, FrameImages, FrameResult, ImageData, Status};
use serde_json::json;

use super::ParamArgs;

/// Arguments of `run-frame`.
#[derive(Debug, Args)]
pub struct RunFrameArgs {
    /// Reference colour image (PNG or JPEG): the left image of a stereo pair with
    /// `--right`.
    #[arg(long, value_name = "IMG")]
    pub image: PathBuf,
    /// Its disparity: 16-bit PNG, value = disparity x 256, 0 = invalid.
    #[arg(long, value_name = "DISP.png", required_unless_present = "right")]
    pub disparity: Option<PathBuf>,
    /// The right image of a rectified stereo pair whose left image is `--image` (PNG or
    /// JPEG, the same size): the server's matcher computes the disparity.
    #[arg(long, value_name = "IMG", conflicts_with = "disparity")]
    pub right: Option<PathBuf>,
    /// Hand labels, 8-bit PNG with codes 0 ground, 1 obstacle, 2 unknown; enables scoring.
    #[arg(long, value_name = "LABELS.png")]
    pub labels: Option<PathBuf>,
    /// Focal length in pixels.
    #[arg(long, value_name = "PX")]
    pub focal: f64,
    /// Stereo baseline in metres.
    #[arg(long, value_name = "M")]
    pub baseline: f64,
    /// Principal point column in pixels (default: the image centre, `(width - 1) / 2`).
    #[arg(long, value_name = "PX", requires = "cy")]
    pub cx: Option<f64>,
    /// Principal point row in pixels (default: the image centre, `(height - 1) / 2`).
    #[arg(long, value_name = "PX", requires = "cx")]
    pub cy: Option<f64>,
    /// Pipeline parameter overrides.
    #[command(flatten)]
    pub params: ParamArgs,
    /// Write the mask (8-bit PNG of label codes) here.
    #[arg(long, value_name = "MASK.png")]
    pub mask_out: Option<PathBuf>,
    /// Write the cost grid as a picture here: forward up, the vehicle at the bottom
    /// centre (red), unknown grey, free white, obstacles dark grey to black by cost.
    #[arg(long, value_name = "COSTMAP.png")]
    pub costmap_out: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))
}

/// PNG or JPEG by the file's magic bytes.
fn image_data(path: &Path, bytes: Vec<u8>) -> anyhow::Result<ImageData> {
    if bytes.starts_with(b"\x89PNG") {
        Ok(ImageData::Png { data: bytes })
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        Ok(ImageData::Jpeg { data: bytes })
    } else {
        bail!("{}: not a PNG or JPEG file", path.display())
    }
}

/// The second input file: the right image of a stereo pair, or the disparity.
fn second_file(args: &RunFrameArgs) -> anyhow::Result<&Path> {
    match (&args.right, &args.disparity) {
        (Some(right), _) => Ok(right),
        (None, Some(disparity)) => Ok(disparity),
        (None, None) => bail!("give --disparity DISP.png, or --right IMG for a stereo pair"),
    }
}

/// The frame's images: a stereo pair with `--right`, else the image and its disparity.
fn images(args: &RunFrameArgs, second: &Path) -> anyhow::Result<FrameImages> {
    let image = image_data(&args.image, read(&args.image)?)?;
    Ok(if args.right.is_some() {
        FrameImages::Stereo {
            left: image,
            right: image_data(second, read(second)?)?,
        }
    } else {
        FrameImages::Disparity {
            image,
            disparity: ImageData::Png {
                data: read(second)?,
            },
        }
    })
}

/// Runs the subcommand.
pub fn run(args: &RunFrameArgs) -> anyhow::Result<()> {
    let params = args.params.params()?;
    let second = second_file(args)?;
    let frame = Frame {
        vehicle: "run-frame".into(),
        seq: 0,
        timestamp_ns: 0,
        camera: Camera {
            cx_px: args.cx,
            cy_px: args.cy,
            ..Camera::new(args.focal, args.baseline)
        },
        images: images(args, second)?,
        overrides: Default::default(),
    };
    let result = wire::run_frame(&mut Pipeline::new(), &frame, &params).map_err(|e| match &e {
        FrameError::Image { part, source } => {
            let path = if matches!(*part, "image" | "left") {
                args.image.as_path()
            } else {
                second
            };
            anyhow::anyhow!("{}: {source}", path.display())
        }
        FrameError::SizeMismatch { .. } => {
            anyhow::anyhow!("{} and {}: {e}", args.image.display(), second.display())
        }
        _ => anyhow::Error::new(e.clone()),
    })?;
    let confusion = match &args.labels {
        Some(path) => {
            let labels = pixels::decode_labels(&read(path)?, DEFAULT_MAX_PIXELS)
                .with_context(|| format!("{}: not a label PNG", path.display()))?;
            if (labels.width as u32, labels.height as u32) != (result.width, result.height) {
                bail!(
                    "{}: labels are {}x{}, the image is {}x{}",
                    path.display(),
                    labels.width,
                    labels.height,
                    result.width,
                    result.height
                );
            }
            Some(Confusion::of(&result.mask, &labels.data))
        }
        None => None,
    };
    if let Some(path) = &args.mask_out {
        let png =
            pixels::encode_mask_png(result.width as usize, result.height as usize, &result.mask);
        std::fs::write(path, png).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.costmap_out {
        let Some(costmap) = &result.costmap else {
            bail!(
                "{}: no cost grid to write (the frame has no ground plane, or costmap_enabled is off)",
                path.display()
            );
        };
        let (width, height, rgb) = costmap.picture();
        std::fs::write(path, pixels::encode_rgb_png(width, height, rgb))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let text = if args.json {
        serde_json::to_string_pretty(&json_report(&result, confusion.as_ref()))? + "\n"
    } else {
        text_report(&result, confusion.as_ref())
    };
    super::print_stdout(&text)?;
    Ok(())
}

fn json_report(result: &FrameResult, confusion: Option<&Confusion>) -> serde_json::Value {
    let timings: serde_json::Map<_, _> = result
        .timings_ms
        .stages()
        .iter()
        .map(|(stage, ms)| (stage.to_string(), json!(ms)))
        .collect();
    let weights: serde_json::Map<_, _> = result
        .feature_names
        .iter()
        .zip(&result.feature_weights)
        .map(|(name, w)| (name.clone(), json!(w)))
        .collect();
    json!({
        "status": result.status,
        "degenerate": result.degenerate,
        "width": result.width,
        "height": result.height,
        "support_vectors": result.support_vectors,
        "feature_weights": weights,
        "ground_plane": result.ground_plane,
        "frame_plane": result.frame_plane,
        "label_counts": result.label_counts,
        "timings_ms": timings,
        "costmap": result.costmap,
        "confusion": confusion,
        "sensitivity": confusion.and_then(Confusion::sensitivity),
        "specificity": confusion.and_then(Confusion::specificity),
        "gmeans": confusion.and_then(Confusion::gmeans),
    })
}

fn text_report(result: &FrameResult, confusion: Option<&Confusion>) -> String {
    let mut out = String::new();
    let w = &mut out;
    match (&result.status, &result.degenerate) {
        (Status::Degenerate, Some(d)) => {
            // The reason by its wire name (`no_near_field`), as `--json` and the service
            // write it, not its Rust name.
            let reason = serde_json::to_value(d.reason)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default();
            let _ = writeln!(w, "status: degenerate ({reason}: {})", d.message);
        }
        _ => {
            let _ = writeln!(w, "status: ok");
        }
    }
    let _ = writeln!(
        w,
        "image: {}x{}, {} patches",
        result.width,
        result.height,
        result.decision_values.len()
    );
    if let Some(p) = &result.ground_plane {
        let _ = writeln!(
            w,
            "ground plane: d = {:.5} u + {:.5} v + {:.3} ({} inliers, camera height {:.2} m, tilt {:.1} deg)",
            p.a, p.b, p.c, p.inliers, p.camera_height_m, p.tilt_deg
        );
    }
    let c = &result.label_counts;
    let _ = writeln!(
        w,
        "labels: basic {} ground / {} obstacle, kept {} / {}, training patches {} / {}",
        c.basic_ground,
        c.basic_obstacle,
        c.kept_ground,
        c.kept_obstacle,
        c.training_ground,
        c.training_obstacle
    );
    let _ = writeln!(w, "support vectors: {}", result.support_vectors);
    if let Some(map) = &result.costmap {
        let count = |keep: fn(i8) -> bool| map.data.iter().filter(|&&c| keep(c)).count();
        let _ = writeln!(
            w,
            "cost grid: {}x{} cells of {} m in {}: {} free, {} obstacle, {} unknown",
            map.width,
            map.height,
            map.resolution_m,
            map.frame_id,
            count(|c| (0..50).contains(&c)),
            count(|c| c >= 50),
            count(|c| c < 0)
        );
    }
    let _ = writeln!(w, "feature weights:");
    for (name, weight) in result.feature_names.iter().zip(&result.feature_weights) {
        let _ = writeln!(w, "  {name:<20} {weight:.4}");
    }
    let _ = writeln!(w, "timings (ms):");
    for (stage, ms) in result.timings_ms.stages() {
        let _ = writeln!(w, "  {stage:<10} {ms:8.2}");
    }
    if let Some(c) = confusion {
        let pct = |x: Option<f64>| x.map_or("n/a".to_string(), |x| format!("{:.1}%", 100.0 * x));
        let _ = writeln!(
            w,
            "sensitivity {}  specificity {}  G-means {}  (TP {} FP {} TN {} FN {})",
            pct(c.sensitivity()),
            pct(c.specificity()),
            pct(c.gmeans()),
            c.tp,
            c.fp,
            c.tn,
            c.fn_
        );
    }
    out
}
