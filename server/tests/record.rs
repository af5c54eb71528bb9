//! `farsight-server serve --record FILE.mcap`, as a process: frames over HTTP, then
//! SIGTERM; the file is read back with the `mcap` crate's reader (an independent
//! implementation of the format) and holds every frame's messages.

use std::collections::BTreeMap;
use std::io::{BufRead as _, BufReader, Read as _, Write as _};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine as _;
use farsight_proto::{Camera, Frame, FrameImages, ImageData, pixels};

#[path = "../core/tests/common/box_scene.rs"]
mod box_scene;
use box_scene::box_scene;

/// A 320 x 240 road scene: sky above the middle row, a ground plane seen from 1.2 m
/// below it and a box standing on it (raw RGB and f32 disparity).
fn frame(seq: u64) -> Frame {
    let (w, h) = (320usize, 240usize);
    let (rgb, disparity) = box_scene(w, h);
    Frame {
        vehicle: "rec1".into(),
        seq,
        timestamp_ns: 1_700_000_000_000_000_000 + seq * 100_000_000,
        camera: Camera::new(500.0, 0.12),
        images: FrameImages::Disparity {
            image: ImageData::Rgb8 {
                width: w as u32,
                height: h as u32,
                data: rgb,
            },
            disparity: pixels::disparity_f32_le(w, h, &disparity),
        },
        overrides: Default::default(),
    }
}

/// POSTs `frame` as CBOR over plain HTTP/1.1; returns the status code.
fn post(addr: &str, frame: &Frame) -> u16 {
    let mut body = Vec::new();
    ciborium::into_writer(frame, &mut body).unwrap();
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .unwrap();
    write!(
        stream,
        "POST /v1/frames HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/cbor\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .unwrap();
    stream.write_all(&body).unwrap();
    let mut answer = String::new();
    let _ = stream.read_to_string(&mut answer);
    answer
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

#[test]
fn serve_records_every_frame_and_finishes_the_file_on_sigterm() {
    let path = std::env::temp_dir().join(format!("farsight-record-{}.mcap", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_farsight-server"))
        .args([
            "serve",
            "--http-addr",
            "127.0.0.1:0",
            "--zenoh-enabled",
            "false",
        ])
        .args(["--workers", "1", "--record"])
        .arg(&path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the server starts");
    // Log lines share standard output; the address is on the `listening on` line.
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let addr = loop {
        let mut line = String::new();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "no listening line"
        );
        if let Some((_, addr)) = line.trim().split_once("listening on http://") {
            break addr.to_owned();
        }
    };
    // Keep draining the log so that the server never blocks on a full pipe.
    std::thread::spawn(move || std::io::copy(&mut stdout, &mut std::io::sink()));
    let frames = 4;
    for seq in 1..=frames {
        assert_eq!(post(&addr, &frame(seq)), 200, "frame {seq}");
    }
    // SAFETY: `kill` with a child's pid and a signal number has no memory effects.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");

    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("the file was finished: it has a summary");
    let schemas: Vec<&str> = summary.schemas.values().map(|s| s.name.as_str()).collect();
    for name in [
        "foxglove.CompressedImage",
        "foxglove.Grid",
        "farsight.Figures",
    ] {
        assert!(schemas.contains(&name), "{schemas:?}");
    }
    let mut seqs: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        assert_eq!(message.channel.message_encoding, "json");
        let json: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        let topic = message.channel.topic.clone();
        match topic.as_str() {
            "/rec1/overlay" | "/rec1/image" => {
                let data = base64::engine::general_purpose::STANDARD
                    .decode(json["data"].as_str().unwrap())
                    .unwrap();
                let image = pixels::decode_rgb(&ImageData::Jpeg { data }, 1 << 20).unwrap();
                assert_eq!((image.width, image.height), (320, 240));
                assert_eq!(json["format"], "jpeg");
            }
            "/rec1/costmap" => {
                assert_eq!(json["frame_id"], "rec1/ground");
                assert_eq!(json["fields"][0]["type"], 2);
                let cells = json["column_count"].as_u64().unwrap() * 200;
                let data = base64::engine::general_purpose::STANDARD
                    .decode(json["data"].as_str().unwrap())
                    .unwrap();
                assert_eq!(data.len() as u64, cells);
            }
            "/rec1/figures" => {
                assert_eq!(json["seq"].as_u64().unwrap(), u64::from(message.sequence));
                assert_eq!(json["feature_weights"].as_array().unwrap().len(), 38);
            }
            other => panic!("unexpected topic {other}"),
        }
        assert_eq!(
            message.log_time,
            1_700_000_000_000_000_000 + u64::from(message.sequence) * 100_000_000
        );
        seqs.entry(topic).or_default().push(message.sequence);
    }
    let every: Vec<u32> = (1..=frames as u32).collect();
    for topic in [
        "/rec1/image",
        "/rec1/overlay",
        "/rec1/costmap",
        "/rec1/figures",
    ] {
        let mut got = seqs.get(topic).cloned().unwrap_or_default();
        got.sort();
        assert_eq!(got, every, "{topic}");
    }
}
