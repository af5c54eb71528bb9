//! The replay end to end: scoring through a processor with a known answer, the reports it
//! writes, and the embedded pipeline on the LAGR fixture and a tiny dir dataset.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use common::{TINY_CAMERA, TINY_H, TINY_W, scratch_dir, tiny_frame};
use farsight_client::datasets::Dataset;
use farsight_client::datasets::dir::{DirDataset, DirManifest, DirWriter};
use farsight_client::datasets::lagr::{LAGR_DEFAULT_CAMERA, LagrDataset};
use farsight_client::metrics;
use farsight_client::replay::{
    DatasetRun, EmbeddedProcessor, FarFieldSource, FrameProcessor, FrameRecord, Outcome,
    ProcessError, ReplayConfig, ReplayError, Row, run_dataset,
};
use farsight_client::report::summary::summarize;
use farsight_client::report::{table, write_reports};
use farsight_proto::{
    FEATURE_NAMES, Frame, FrameImages, FrameResult, GROUND, LabelCounts, Labeling, OBSTACLE,
    ParamValue, Params, Status, Timings, UNKNOWN, pixels,
};

/// Classifies the tiny scene by its known ground plane `d = 0.1 * (v - 40)`: obstacle
/// where the disparity exceeds it by 2.45 px or more, ground elsewhere, unknown without
/// disparity (ground everywhere for stereo frames). Reports 10 support vectors for basic labels and 5 for confidence labels.
/// Fails on the frame whose `seq` is `fail_seq`.
struct PlaneProcessor {
    fail_seq: Option<u64>,
}

impl FrameProcessor for PlaneProcessor {
    fn describe(&self) -> String {
        "plane".into()
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(PlaneProcessor {
            fail_seq: self.fail_seq,
        }))
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        if Some(frame.seq) == self.fail_seq {
            return Err(ProcessError {
                processor: self.describe(),
                source: "refused".into(),
            });
        }
        let map = match &frame.images {
            FrameImages::Disparity { disparity, .. } => {
                pixels::decode_disparity(disparity, pixels::DEFAULT_MAX_PIXELS).unwrap()
            }
            // A stereo frame: no disparity, so everything is classified ground below.
            FrameImages::Stereo { left, .. } => {
                let rgb = pixels::decode_rgb(left, pixels::DEFAULT_MAX_PIXELS).unwrap();
                pixels::DisparityMap {
                    width: rgb.width,
                    height: rgb.height,
                    data: vec![0.0; rgb.width * rgb.height],
                }
            }
        };
        let mask = map
            .data
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let plane = 0.1 * ((i / map.width) as f32 - 40.0);
                if d.is_nan() {
                    UNKNOWN
                } else if d >= plane + 2.45 {
                    OBSTACLE
                } else {
                    GROUND
                }
            })
            .collect();
        Ok(FrameResult {
            vehicle: frame.vehicle.clone(),
            seq: frame.seq,
            status: Status::Ok,
            degenerate: None,
            width: map.width as u32,
            height: map.height as u32,
            patch_size: 10,
            patches_x: 16,
            patches_y: 12,
            mask,
            decision_values: vec![0.0; 16 * 12],
            support_vectors: if params.labeling == Labeling::Basic {
                10
            } else {
                5
            },
            feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            feature_weights: vec![1.0; FEATURE_NAMES.len()],
            ground_plane: None,
            frame_plane: None,
            label_counts: LabelCounts::default(),
            timings_ms: Timings {
                total: 2.0,
                ..Timings::default()
            },
            skipped_frames: 0,
            costmap: None,
            model_source: None,
            memory_models: Vec::new(),
            own_weight: None,
        })
    }
}

fn write_tiny_dataset(dir: &Path, frames: u32) {
    // The tiny camera (200 px, 0.1 m) puts the whole ground below the robust profile's
    // 8 px near-field floor (2.5 m): a 7 m near field, as the paper's, for every row.
    let manifest = DirManifest {
        name: "tiny".into(),
        camera: TINY_CAMERA,
        pipeline: BTreeMap::from([("near_range_m".into(), ParamValue::Float(7.0))]),
    };
    let mut writer = DirWriter::create(dir, &manifest).unwrap();
    for seed in 0..frames {
        writer
            .write_frame(seed as usize, &tiny_frame(seed + 1), None)
            .unwrap();
    }
}

fn config(rows: Vec<Row>, max_frames: Option<usize>, overlay_dir: Option<&Path>) -> ReplayConfig {
    ReplayConfig {
        params: Params::default(),
        explicit_keys: vec!["labeling".into(), "weighting".into()],
        rows,
        max_frames,
        overlays: 1,
        overlay_dir: overlay_dir.map(Path::to_owned),
        concurrency: 1,
        stop_after_failures: 0,
    }
}

#[test]
fn scores_and_reports_match_hand_counts() {
    let data = scratch_dir("replay-data");
    let out = scratch_dir("replay-out");
    write_tiny_dataset(&data, 2);
    let mut dataset = DirDataset::open(&data).unwrap();
    // The paper's three rows (the ablation's model-memory rows are left out here).
    let rows = Row::ablation()[..3].to_vec();
    let mut seen = 0;
    let run = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: None },
        &config(rows.clone(), None, Some(&out)),
        &mut |_| seen += 1,
    )
    .unwrap();
    assert_eq!((run.frames, run.records.len(), seen), (2, 6, 6));
    assert!(
        run.records
            .iter()
            .all(|r| r.far_field_source == FarFieldSource::Frame)
    );

    let summary = summarize(
        "plane",
        &Params::default(),
        &rows,
        std::slice::from_ref(&run),
    );
    let basic = &summary.datasets[0].rows[0];
    // Per frame: the box (columns 60..90, rows 50..100) is found down to row 95 (8 px
    // >= plane + 2.45, whatever the 0.04 px noise): 30 x 46 = 1380 TP, 30 x 4 = 120 FN; ground rows 41..120 minus the
    // box: 79 x 160 - 1500 = 11140 TN. Far field (d < 200 * 0.1 / 7 = 2.857): ground rows
    // 41..=68 minus the box rows 50..=68: 28 x 160 - 19 x 30 = 3910 pixels, all TN.
    let all = basic.score.all;
    assert_eq!(
        (all.tp, all.fn_, all.tn, all.fp, all.unscored),
        (2 * 1380, 2 * 120, 2 * 11140, 0, 0)
    );
    assert_eq!(metrics::labelled(&all), 2 * 12640);
    assert!((basic.g_mean_all.unwrap() - (1380.0f64 / 1500.0).sqrt()).abs() < 1e-12);
    let far = basic.score.far;
    assert_eq!(
        (far.tn, metrics::labelled(&far), far.tp + far.fn_),
        (2 * 3910, 2 * 3910, 0)
    );
    assert_eq!(basic.g_mean_far, None);
    assert_eq!(basic.mean_support_vectors, Some(10.0));
    assert_eq!(summary.datasets[0].rows[1].mean_support_vectors, Some(5.0));
    assert_eq!(basic.mean_server_ms, Some(2.0));
    assert_eq!(summary.datasets[0].far_field_sources.frame, 2);

    // The overlay of the sampled frame: input, labels, far field and three rows.
    assert_eq!(run.overlays.len(), 1);
    let figure = &run.overlays[0];
    assert_eq!(figure.tiles.len(), 6);
    let png = std::fs::read(out.join(&figure.path)).unwrap();
    let img = pixels::decode_rgb(
        &farsight_proto::ImageData::Png { data: png },
        pixels::DEFAULT_MAX_PIXELS,
    )
    .unwrap();
    assert_eq!((img.width, img.height), (3 * TINY_W + 8, 2 * TINY_H + 4));

    write_reports(&out, &summary, std::slice::from_ref(&run)).unwrap();
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(
        csv.lines()
            .nth(1)
            .unwrap()
            .starts_with("tiny,000000,0,basic,ok,,10,")
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["datasets"][0]["rows"][2]["row"], "confidence+saliency");
    assert_eq!(json["datasets"][0]["rows"][0]["score"]["all"]["fn_"], 240);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Table I.") && html.contains("Table II.") && html.contains(&figure.path));
    let text = table::render_text(&summary);
    assert!(
        text.contains("SSL with confidence-based auto labeling"),
        "{text}"
    );
    assert!(text.contains("95.9%"), "{text}");
    std::fs::remove_dir_all(&data).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn stereo_frames_without_reference_disparity_have_no_far_field() {
    let data = scratch_dir("replay-stereo");
    let manifest = DirManifest {
        name: "tiny-stereo".into(),
        camera: TINY_CAMERA,
        pipeline: BTreeMap::new(),
    };
    let mut frame = tiny_frame(1);
    let FrameImages::Disparity { image, .. } = frame.frame.images else {
        unreachable!("tiny frames carry a disparity");
    };
    frame.frame.images = FrameImages::Stereo {
        left: image.clone(),
        right: image,
    };
    DirWriter::create(&data, &manifest)
        .unwrap()
        .write_frame(0, &frame, None)
        .unwrap();
    let mut dataset = DirDataset::open(&data).unwrap();
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    let run = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: None },
        &config(rows, None, None),
        &mut |_| {},
    )
    .unwrap();
    let record = &run.records[0];
    assert_eq!(record.far_field_source, FarFieldSource::None);
    let score = record.score.unwrap();
    // All ground: 11140 TN and the box's 1500 obstacle pixels missed; no far field.
    assert_eq!(
        (score.all.tn, score.all.fn_, score.all.tp),
        (11140, 1500, 0)
    );
    assert_eq!(metrics::labelled(&score.far), 0);
    std::fs::remove_dir_all(&data).unwrap();
}

#[test]
fn processor_failures_are_recorded_and_frames_limited() {
    let data = scratch_dir("replay-fail");
    write_tiny_dataset(&data, 3);
    let mut dataset = DirDataset::open(&data).unwrap();
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    let run = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: Some(1) },
        &config(rows.clone(), Some(2), None),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(run.records.len(), 2);
    assert!(matches!(&run.records[1].outcome, Outcome::Error(m) if m.contains("refused")));
    assert!(run.records[1].score.is_none());
    let summary = summarize("plane", &Params::default(), &rows, &[run]);
    let row = &summary.datasets[0].rows[0];
    assert_eq!((row.ok, row.errors, row.scored), (1, 1, 1));
    assert!(summary.datasets[0].overlays.is_empty());
    std::fs::remove_dir_all(&data).unwrap();
}

/// A [`PlaneProcessor`] over a stream that loses the frame whose `seq` is `lost_seq`
/// (no answer, as ROS 2 topics may lose a frame).
struct LosesOne {
    lost_seq: u64,
}

impl FrameProcessor for LosesOne {
    fn describe(&self) -> String {
        "lossy".into()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        if frame.seq == self.lost_seq {
            return Err(ProcessError {
                processor: self.describe(),
                source: Box::new(farsight_client::zenoh::ZenohError::Lost {
                    waited: std::time::Duration::from_secs(30),
                    missing: "the stats came, the mask did not".into(),
                }),
            });
        }
        PlaneProcessor { fail_seq: None }.process(frame, params)
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(LosesOne {
            lost_seq: self.lost_seq,
        }))
    }
}

/// Issue 23, item 5: a frame lost on the way failed the whole replay (`no answer within
/// 30s`, exit 1). Now it is counted as lost, named, and the replay goes on and passes.
#[test]
fn a_lost_frame_is_counted_and_the_replay_goes_on() {
    use clap::Parser;
    use farsight_client::replay::args::ReplayCli;
    use farsight_client::replay::cli::run_replay;

    let data = scratch_dir("replay-lost");
    write_tiny_dataset(&data, 3);
    let mut dataset = DirDataset::open(&data).unwrap();
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    let mut processor = LosesOne { lost_seq: 1 };
    let run = run_dataset(
        &mut dataset,
        &mut processor,
        &config(rows.clone(), None, None),
        &mut |_| {},
    )
    .unwrap();
    assert!(
        matches!(&run.records[1].outcome, Outcome::Lost(m) if m.contains("the mask did not")),
        "{:?}",
        run.records[1].outcome
    );
    assert_eq!(run.records[1].outcome.status(), "lost");
    let summary = summarize("lossy", &Params::default(), &rows, &[run]);
    let row = &summary.datasets[0].rows[0];
    assert_eq!((row.ok, row.errors, row.lost, row.scored), (2, 0, 1, 2));
    assert!(table::render_text(&summary).contains("2/0/0/1"));

    let cli = ReplayCli::parse_from([
        "farsight-replay",
        data.to_str().unwrap(),
        "--no-progress",
        "--json",
    ]);
    let summary = run_replay(&cli.replay, &mut processor).expect("a lost frame fails no run");
    assert_eq!(summary.datasets[0].rows[0].lost, 1);
    std::fs::remove_dir_all(&data).unwrap();
}

/// A [`PlaneProcessor`] whose server "dies" after `answered` calls: every later call
/// fails, as a request to a closed port does. Counts the calls over all its forks.
struct DiesAfter {
    answered: usize,
    calls: Arc<AtomicUsize>,
}

impl FrameProcessor for DiesAfter {
    fn describe(&self) -> String {
        "dies".into()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        if self.calls.fetch_add(1, Ordering::SeqCst) < self.answered {
            return PlaneProcessor { fail_seq: None }.process(frame, params);
        }
        Err(ProcessError {
            processor: self.describe(),
            source: "Connection refused".into(),
        })
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(DiesAfter {
            answered: self.answered,
            calls: Arc::clone(&self.calls),
        }))
    }
}

#[test]
fn a_replay_stops_after_repeated_failures_instead_of_trying_every_frame() {
    let data = scratch_dir("replay-stop");
    write_tiny_dataset(&data, 12);
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    for lanes in [1, 3] {
        let calls = Arc::new(AtomicUsize::new(0));
        let mut processor = DiesAfter {
            answered: 2,
            calls: Arc::clone(&calls),
        };
        let mut config = config(rows.clone(), None, None);
        config.stop_after_failures = 3;
        config.concurrency = lanes;
        let mut dataset = DirDataset::open(&data).unwrap();
        let stopped = run_dataset(&mut dataset, &mut processor, &config, &mut |_| {}).unwrap_err();
        let text = stopped.to_string();
        assert!(
            matches!(&stopped, ReplayError::Stopped { failed: 3, frame, .. } if frame == "000004"),
            "{text}"
        );
        assert!(text.contains("3 frames in a row failed") && text.contains("Connection refused"));
        // Two answers, three failures, and at most the frames already handed to the lanes.
        let tried = calls.load(Ordering::SeqCst);
        assert!(
            (5..=5 + lanes).contains(&tried),
            "{tried} calls with {lanes} lanes"
        );
    }
    // 0 never stops.
    let mut processor = DiesAfter {
        answered: 2,
        calls: Arc::default(),
    };
    let mut dataset = DirDataset::open(&data).unwrap();
    let config_never = config(rows.clone(), None, None);
    let run = run_dataset(&mut dataset, &mut processor, &config_never, &mut |_| {}).unwrap();
    assert_eq!(run.records.len(), 12);
    // A failure between answers does not count towards a stop.
    let mut config = config(rows.clone(), None, None);
    config.stop_after_failures = 2;
    let mut dataset = DirDataset::open(&data).unwrap();
    let run = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: Some(3) },
        &config,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(run.records.len(), 12);
    std::fs::remove_dir_all(&data).unwrap();
}

/// A [`PlaneProcessor`] that holds each call for a while and counts the calls in flight
/// over all its forks; it panics on the frame whose `seq` is `panic_seq`.
struct LaneProcessor {
    plane: PlaneProcessor,
    hold: std::time::Duration,
    panic_seq: Option<u64>,
    in_flight: Arc<AtomicUsize>,
    most_in_flight: Arc<AtomicUsize>,
    forks: Arc<AtomicUsize>,
}

impl LaneProcessor {
    fn new(hold_ms: u64, panic_seq: Option<u64>) -> Self {
        LaneProcessor {
            plane: PlaneProcessor { fail_seq: None },
            hold: std::time::Duration::from_millis(hold_ms),
            panic_seq,
            in_flight: Arc::default(),
            most_in_flight: Arc::default(),
            forks: Arc::default(),
        }
    }
}

impl FrameProcessor for LaneProcessor {
    fn describe(&self) -> String {
        "lanes".into()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        let now = self.in_flight.fetch_add(1, Ordering::SeqCst) + 1;
        self.most_in_flight.fetch_max(now, Ordering::SeqCst);
        std::thread::sleep(self.hold);
        self.in_flight.fetch_sub(1, Ordering::SeqCst);
        if Some(frame.seq) == self.panic_seq {
            panic!("lane test panic");
        }
        self.plane.process(frame, params)
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        self.forks.fetch_add(1, Ordering::SeqCst);
        Ok(Box::new(LaneProcessor {
            plane: PlaneProcessor { fail_seq: None },
            hold: self.hold,
            panic_seq: self.panic_seq,
            in_flight: Arc::clone(&self.in_flight),
            most_in_flight: Arc::clone(&self.most_in_flight),
            forks: Arc::clone(&self.forks),
        }))
    }
}

/// The records without their wall-clock times.
fn timeless(run: &DatasetRun) -> Vec<FrameRecord> {
    let mut records = run.records.clone();
    for record in &mut records {
        record.wall_ms = 0.0;
    }
    records
}

#[test]
fn concurrent_lanes_keep_the_records_of_a_sequential_replay() {
    let data = scratch_dir("replay-lanes");
    write_tiny_dataset(&data, 6);
    let mut dataset = DirDataset::open(&data).unwrap();
    let sequential = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: None },
        &config(Row::ablation(), None, None),
        &mut |_| {},
    )
    .unwrap();
    let mut lanes = LaneProcessor::new(100, None);
    let mut concurrent_config = config(Row::ablation(), None, None);
    concurrent_config.concurrency = 3;
    let mut order = Vec::new();
    let concurrent = run_dataset(&mut dataset, &mut lanes, &concurrent_config, &mut |r| {
        order.push((r.index, r.row.clone()))
    })
    .unwrap();
    assert_eq!(timeless(&concurrent), timeless(&sequential));
    // Progress is reported in frame and row order.
    let expected: Vec<(usize, String)> = (0..6)
        .flat_map(|i| Row::ablation().into_iter().map(move |r| (i, r.name)))
        .collect();
    assert_eq!(order, expected);
    assert_eq!(lanes.forks.load(Ordering::SeqCst), 2);
    assert_eq!(lanes.most_in_flight.load(Ordering::SeqCst), 3);
    std::fs::remove_dir_all(&data).unwrap();
}

#[test]
fn a_panicking_lane_fails_its_frame_and_the_replay_goes_on() {
    let data = scratch_dir("replay-lane-panic");
    write_tiny_dataset(&data, 4);
    let mut dataset = DirDataset::open(&data).unwrap();
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    let mut lanes = LaneProcessor::new(1, Some(2));
    let mut two_lanes = config(rows, None, None);
    two_lanes.concurrency = 2;
    let run = run_dataset(&mut dataset, &mut lanes, &two_lanes, &mut |_| {}).unwrap();
    let outcomes: Vec<&str> = run.records.iter().map(|r| r.outcome.status()).collect();
    assert_eq!(outcomes, ["ok", "ok", "error", "ok"]);
    assert!(run.records[2].outcome.detail().contains("lane test panic"));
    std::fs::remove_dir_all(&data).unwrap();
}

/// Every row of every frame came back `ok` with a model, and scores sensibly.
fn check_embedded_run(run: &DatasetRun, frames: usize, min_g_mean: f64) {
    assert_eq!(run.records.len(), frames * Row::ablation().len());
    for record in &run.records {
        assert_eq!(
            record.outcome,
            Outcome::Ok,
            "{} {}",
            record.frame,
            record.row
        );
        assert!(
            record.support_vectors > 0,
            "{} {}",
            record.frame,
            record.row
        );
        let score = record.score.unwrap();
        assert!(
            score.all.coverage().unwrap() > 0.9,
            "{} {}: {score:?}",
            record.frame,
            record.row
        );
        let g = score.all.gmeans().unwrap();
        assert!(
            g > min_g_mean,
            "{} {}: G-means {g}",
            record.frame,
            record.row
        );
    }
}

#[test]
fn embedded_ablation_on_the_lagr_fixture() {
    let mut dataset = LagrDataset::open(&common::lagr_fixture(), LAGR_DEFAULT_CAMERA).unwrap();
    let frames = dataset.len();
    let run = run_dataset(
        &mut dataset,
        &mut EmbeddedProcessor::new(),
        &config(Row::ablation(), None, None),
        &mut |_| {},
    )
    .unwrap();
    check_embedded_run(&run, frames, 0.8);
}

#[test]
fn embedded_ablation_on_a_tiny_dir_dataset() {
    let data = scratch_dir("replay-embedded");
    write_tiny_dataset(&data, 2);
    let mut dataset = DirDataset::open(&data).unwrap();
    let run = run_dataset(
        &mut dataset,
        &mut EmbeddedProcessor::new(),
        &config(Row::ablation(), None, None),
        &mut |_| {},
    )
    .unwrap();
    check_embedded_run(&run, 2, 0.8);
    std::fs::remove_dir_all(&data).unwrap();
}

#[test]
fn the_binary_records_every_frame_to_an_mcap_file() {
    let data = scratch_dir("replay-record-data");
    write_tiny_dataset(&data, 3);
    let file = data.join("replay.mcap");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .arg(&data)
        .args(["--no-progress", "--concurrency", "2", "--record"])
        .arg(&file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("recorded 3 frames"), "{stderr}");
    let bytes = std::fs::read(&file).unwrap();
    assert!(
        mcap::Summary::read(&bytes).unwrap().is_some(),
        "a finished file"
    );
    let mut topics: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().unwrap().name.clone();
        let expected = match message.channel.topic.rsplit('/').next().unwrap() {
            "image" | "overlay" => "foxglove.CompressedImage",
            "costmap" => "foxglove.Grid",
            _ => "farsight.Figures",
        };
        assert_eq!(schema, expected, "{}", message.channel.topic);
        let topic = message.channel.topic.rsplit('/').next().unwrap().to_owned();
        topics.entry(topic).or_default().push(message.sequence);
    }
    for topic in ["image", "overlay", "figures"] {
        let mut seqs = topics.remove(topic).unwrap_or_default();
        seqs.sort();
        seqs.dedup();
        assert_eq!(seqs.len(), 3, "{topic}: {seqs:?}");
    }
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .arg(&data)
        .args(["--ablation", "--record"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        !refused.status.success(),
        "--record conflicts with --ablation"
    );
}

#[test]
fn the_binary_replays_and_writes_reports() {
    let data = scratch_dir("replay-bin-data");
    let out = scratch_dir("replay-bin-out");
    write_tiny_dataset(&data, 2);
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .arg(&data)
        .args([
            "--ablation",
            "--frames",
            "1",
            "--json",
            "--no-progress",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["processor"], "embedded pipeline");
    assert_eq!(json["datasets"][0]["frames"], 1);
    assert_eq!(json["datasets"][0]["rows"].as_array().unwrap().len(), 6);
    for file in ["frames.csv", "summary.json", "report.html"] {
        assert!(out.join(file).is_file(), "{file}");
    }
    // One overlay figure, and beside it each row's cost-grid picture, shown in the report.
    let files: Vec<String> = std::fs::read_dir(out.join("overlays"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let grids = files.iter().filter(|f| f.ends_with("_grid.png")).count();
    assert_eq!((files.len() - grids, grids), (1, 6), "{files:?}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(html.matches(": cost grid</figcaption>").count(), 6);
    std::fs::remove_dir_all(&data).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn the_binary_rejects_what_is_not_a_dataset() {
    let empty = scratch_dir("replay-bin-empty");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .arg(&empty)
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("not a dataset"));
    std::fs::remove_dir_all(&empty).unwrap();
}

#[test]
fn the_synth_subcommand_writes_a_dir_dataset() {
    let out = scratch_dir("replay-synth");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .args([
            "synth", "ds1", "--frames", "2", "--width", "160", "--height", "120", "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut dataset = DirDataset::open(&out).unwrap();
    assert_eq!(dataset.len(), 2);
    let frame = dataset.frame(1).unwrap();
    assert_eq!(frame.labels.map(|l| l.len()), Some(160 * 120));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn the_binary_replays_a_synthetic_dataset() {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"))
        .args([
            "synth:ds2",
            "--frames",
            "2",
            "--ablation",
            "--json",
            "--no-progress",
        ])
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let dataset = &json["datasets"][0];
    assert_eq!(dataset["paper_column"], "DS2");
    assert_eq!(dataset["frames"], 2);
    for row in dataset["rows"].as_array().unwrap() {
        assert_eq!(row["errors"], 0, "{row}");
        assert_eq!(row["scored"], 2, "{row}");
        // Synthetic scenes have the geometry: every frame's grid is scored per cell.
        assert_eq!(row["grid_scored"], 2, "{row}");
        if row["ok"].as_u64() > Some(0) {
            let g = row["g_mean_grid"].as_f64().expect("a ground-grid G-means");
            let coverage = row["coverage_grid"].as_f64().unwrap();
            assert!(g > 0.5 && coverage > 0.2, "{row}");
        }
    }
}

#[test]
fn a_replay_with_failed_frames_exits_non_zero_and_names_the_cause() {
    let data = scratch_dir("replay-bin-refused");
    write_tiny_dataset(&data, 2);
    // A port nobody listens on: every frame fails with "connection refused".
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let replay = |allow: bool| {
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_farsight-replay"));
        command
            .arg(&data)
            .args(["--no-progress", "--server"])
            .arg(format!("http://127.0.0.1:{port}"));
        if allow {
            command.arg("--allow-failures");
        }
        command.output().unwrap()
    };
    let failed = replay(false);
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(failed.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("2 of 2 frame runs failed"), "{stderr}");
    assert!(
        stderr.to_lowercase().contains("connection refused"),
        "the cause is missing: {stderr}"
    );
    let allowed = replay(true);
    assert!(
        allowed.status.success(),
        "{}",
        String::from_utf8_lossy(&allowed.stderr)
    );
    std::fs::remove_dir_all(&data).unwrap();
}

/// A dataset whose frames claim to come from vehicle `*`.
struct WildcardVehicle(DirDataset);

impl Dataset for WildcardVehicle {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn len(&self) -> usize {
        self.0.len()
    }
    fn camera(&self) -> farsight_proto::Camera {
        self.0.camera()
    }
    fn frame(
        &mut self,
        index: usize,
    ) -> Result<farsight_client::datasets::LabeledFrame, farsight_client::datasets::DatasetError>
    {
        let mut frame = self.0.frame(index)?;
        frame.frame.vehicle = "*".into();
        Ok(frame)
    }
}

#[test]
fn the_replay_refuses_a_wildcard_vehicle() {
    let data = scratch_dir("replay-wildcard");
    write_tiny_dataset(&data, 1);
    let mut dataset = WildcardVehicle(DirDataset::open(&data).unwrap());
    let rows = vec![Row::new(Labeling::Basic, farsight_proto::Weighting::None)];
    let refused = run_dataset(
        &mut dataset,
        &mut PlaneProcessor { fail_seq: None },
        &config(rows, None, None),
        &mut |_| {},
    )
    .unwrap_err();
    assert!(refused.to_string().contains("`*`"), "{refused}");
    std::fs::remove_dir_all(&data).unwrap();
}
