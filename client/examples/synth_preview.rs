//! Writes one synthetic frame as PNGs to look at: left and right images, hand labels
//! (green ground, red obstacle, blue unknown), exact and measured disparity (brighter is
//! nearer, black invalid), and prints the render time.
//!
//! `cargo run --release -p farsight-client --example synth_preview -- ds1 0 /tmp/synth [WIDTH HEIGHT [REPEAT]]`
//!
//! With `REPEAT`, the frame is rendered that many times more and the median wall time of
//! one full render (both cameras, exact and measured disparity, labels) is printed.

use std::time::Instant;

use farsight_client::datasets::synth::{Scenario, SynthDataset, SynthOptions};
use farsight_proto::pixels::{encode_grey_png, encode_rgb_png};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenario: Scenario = args.first().map_or("ds1", String::as_str).parse()?;
    let index: usize = args.get(1).map_or(Ok(0), |s| s.parse())?;
    let dir = std::path::PathBuf::from(args.get(2).map_or("/tmp/synth", String::as_str));
    let mut options = SynthOptions::default();
    if let (Some(w), Some(h)) = (args.get(3), args.get(4)) {
        options.width = w.parse()?;
        options.height = h.parse()?;
    }
    std::fs::create_dir_all(&dir)?;
    let ds = SynthDataset::new(scenario, options);
    let start = Instant::now();
    let f = ds.render(index)?;
    println!(
        "rendered {} frame {index} ({}x{}) in {:.3} s",
        scenario.name(),
        f.width,
        f.height,
        start.elapsed().as_secs_f64()
    );
    let (w, h) = (f.width, f.height);
    // Label counts, and the measured disparity's density and error on ground, near/far.
    let near_d = 500.0 * w as f32 / 640.0 * 0.2 / 7.0;
    let count = |code: u8| f.labels.iter().filter(|&&l| l == code).count();
    let (mut n, mut valid, mut err) = ([0usize; 2], [0usize; 2], [0f64; 2]);
    for i in 0..w * h {
        if f.surface[i] == 0 {
            let k = usize::from(f.disparity[i] < near_d);
            n[k] += 1;
            if f.measured_disparity[i] > 0.0 {
                valid[k] += 1;
                err[k] += (f.measured_disparity[i] - f.disparity[i]).abs() as f64;
            }
        }
    }
    println!(
        "labels ground/obstacle/unknown {}/{}/{}; ground density near {:.2} far {:.2}; mean |error| near {:.2} px far {:.2} px",
        count(0),
        count(1),
        count(2),
        valid[0] as f64 / n[0].max(1) as f64,
        valid[1] as f64 / n[1].max(1) as f64,
        err[0] / valid[0].max(1) as f64,
        err[1] / valid[1].max(1) as f64,
    );
    let prefix = format!("{}_{index:03}", scenario.name());
    let write =
        |name: &str, png: Vec<u8>| std::fs::write(dir.join(format!("{prefix}_{name}.png")), png);
    write("left", encode_rgb_png(w, h, f.left.clone()))?;
    write("right", encode_rgb_png(w, h, f.right.clone()))?;
    let colours = [[40u8, 180, 40], [210, 40, 40], [40, 60, 200]];
    let labels: Vec<u8> = f
        .labels
        .iter()
        .flat_map(|&l| colours[l.min(2) as usize])
        .collect();
    write("labels", encode_rgb_png(w, h, labels.clone()))?;
    let grey = |d: &[f32]| -> Vec<u8> {
        d.iter()
            .map(|&v| {
                if v > 0.0 {
                    (v * 5.0).min(255.0) as u8
                } else {
                    0
                }
            })
            .collect()
    };
    let (exact, measured) = (grey(&f.disparity), grey(&f.measured_disparity));
    write("disparity", encode_grey_png(w, h, exact.clone()))?;
    write("measured", encode_grey_png(w, h, measured.clone()))?;
    // A 2x2 contact sheet: left | labels / exact | measured disparity.
    let to_rgb = |g: &[u8]| -> Vec<u8> { g.iter().flat_map(|&v| [v, v, v]).collect() };
    let tiles = [f.left.clone(), labels, to_rgb(&exact), to_rgb(&measured)];
    let mut sheet = vec![0u8; 4 * w * h * 3];
    for (k, tile) in tiles.iter().enumerate() {
        let (ox, oy) = ((k % 2) * w, (k / 2) * h);
        for row in 0..h {
            let dst = ((oy + row) * 2 * w + ox) * 3;
            sheet[dst..dst + w * 3].copy_from_slice(&tile[row * w * 3..(row + 1) * w * 3]);
        }
    }
    write("sheet", encode_rgb_png(2 * w, 2 * h, sheet))?;
    println!("wrote {}/{prefix}_*.png", dir.display());
    let repeat: usize = args.get(5).map_or(Ok(0), |s| s.parse())?;
    if repeat > 0 {
        let mut times: Vec<f64> = (0..repeat)
            .map(|_| {
                let start = Instant::now();
                ds.render(index).map(|_| start.elapsed().as_secs_f64())
            })
            .collect::<Result<_, _>>()?;
        times.sort_by(f64::total_cmp);
        println!(
            "median render time over {repeat} runs: {:.3} s",
            times[repeat / 2]
        );
    }
    Ok(())
}
