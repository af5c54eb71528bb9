//! The reliability suite's bad inputs (issue 13): a corpus of malformed, hostile and
//! degenerate inputs sent to every entry point — HTTP multipart, HTTP CBOR, Zenoh
//! pub/sub, Zenoh query, the command-line tools (`farsight-server run-frame`,
//! `farsight-server disparity`, `farsight-replay`) and the dataset readers (LAGR `.mat`,
//! `dir`) — each with the typed outcome it must get. After the corpus the server must
//! still answer `/healthz` and process a valid frame exactly as the pipeline does
//! in-process.
//!
//! Every case compares what it got with what it expects as one line of text, so the
//! Markdown table printed at the end (and written to `CARGO_TARGET_TMPDIR/bad_inputs.md`)
//! is the test's own evidence: `cargo test -p farsight-tests --test bad_inputs --
//! --nocapture`. RELIABILITY.md holds a copy of it.
//!
//! Bad inputs are built from real fixtures (`tests/fixtures`) or by hand (a PNG
//! header declaring 100000 x 100000 pixels, CBOR with lengths of 2^62, MAT-files).
//! Images are small, so the whole test stays well under a minute in a debug build.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use farsight_client::datasets::dir::DirDataset;
use farsight_client::datasets::lagr::{LAGR_DEFAULT_CAMERA, LagrDataset};
use farsight_client::datasets::{Dataset, DatasetError};
use farsight_core::pipeline::FrameLimits;
use farsight_proto::{
    Camera, ErrorBody, Frame, FrameImages, FrameResult, ImageData, ParamValue, pixels,
};
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use reqwest::multipart::{Form, Part};

/// The size of the corpus' frames: small, so the pipeline is quick in a debug build.
const W: usize = 64;
const H: usize = 48;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");

/// The server's pixel limit in this test (a 1024 x 1024 image).
const MAX_PIXELS: u64 = 1 << 20;

// --- The table ------------------------------------------------------------------------

/// One case's line of the table.
struct Row {
    entry: &'static str,
    input: String,
    expected: String,
    got: String,
}

#[derive(Default)]
struct Table {
    rows: Vec<Row>,
}

impl Table {
    fn push(
        &mut self,
        entry: &'static str,
        input: impl Into<String>,
        expected: String,
        got: String,
    ) {
        self.rows.push(Row {
            entry,
            input: input.into(),
            expected,
            got,
        });
    }

    fn markdown(&self) -> String {
        let mut out = String::from(
            "| # | entry point | input | expected | got | |\n|---|---|---|---|---|---|\n",
        );
        for (i, row) in self.rows.iter().enumerate() {
            let verdict = if row.expected == row.got {
                "pass"
            } else {
                "**FAIL**"
            };
            let cell = |s: &str| s.replace('|', "\\|").replace('\n', " ");
            out += &format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                i + 1,
                row.entry,
                cell(&row.input),
                cell(&row.expected),
                cell(&row.got),
                verdict
            );
        }
        out
    }
}

/// Words of Rust's `Debug` output that must never reach a person's error message.
const DEBUG_MARKERS: [&str; 12] = [
    "Some(",
    "None)",
    "Ok(",
    "Err(",
    " { ",
    "kind: ",
    "Io(",
    "Os {",
    "Error(",
    "Syntax(",
    "Semantic(",
    "panicked",
];

/// `got`, or why `message` is not a message for people.
fn checked_message(got: String, message: &str) -> String {
    if message.trim().is_empty() {
        return format!("{got} (empty message)");
    }
    // `image::ColorType`'s Debug names (`L8`, `Rgba16`, ...) as whole words.
    let color_type = message
        .split(|c: char| !c.is_ascii_alphanumeric())
        .find(|word| {
            ["L", "La", "Rgb", "Rgba"].iter().any(|p| {
                word.strip_prefix(p)
                    .is_some_and(|rest| ["8", "16", "32F"].contains(&rest))
            })
        });
    match DEBUG_MARKERS
        .iter()
        .copied()
        .find(|m| message.contains(*m))
        .or(color_type)
    {
        Some(marker) => format!("{got} (message has `{marker}`: {message})"),
        None => got,
    }
}

// --- Bad bytes --------------------------------------------------------------------------

fn fixture(path: &str) -> Vec<u8> {
    std::fs::read(format!("{FIXTURES}/{path}")).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A real PNG (Tsukuba's left image, 384 x 288).
fn real_png() -> Vec<u8> {
    fixture("stereo/middlebury/tsukuba/im3.png")
}

/// The same image as a JPEG.
fn real_jpeg() -> Vec<u8> {
    let rgb = pixels::decode_rgb(&ImageData::Png { data: real_png() }, u64::MAX).unwrap();
    pixels::encode_rgb_jpeg(rgb.width, rgb.height, &rgb.data, 90)
}

fn truncated(mut bytes: Vec<u8>) -> Vec<u8> {
    bytes.truncate(bytes.len() / 2);
    bytes
}

/// `bytes` with their middle overwritten by a pattern (header kept).
fn garbled(mut bytes: Vec<u8>) -> Vec<u8> {
    let n = bytes.len();
    for (i, b) in bytes[n / 4..n / 2].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) ^ 0x5a;
    }
    bytes
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// A PNG whose header declares `width` x `height` RGB pixels, with `idat` as its data.
fn png_declaring(width: u32, height: u32, idat: &[u8]) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    png_chunk(&mut out, b"IDAT", idat);
    png_chunk(&mut out, b"IEND", &[]);
    out
}

/// The decompression bomb: a header of 100000 x 100000 pixels (30 GB of RGB) and a few
/// bytes of zlib data.
fn png_bomb() -> Vec<u8> {
    png_declaring(
        100_000,
        100_000,
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    )
}

/// A real bomb under the header limit: 2000 x 2000 black pixels (12 MB decoded) in a
/// small file, for a server whose limit is a megapixel.
fn png_small_bomb() -> Vec<u8> {
    pixels::encode_rgb_png(2000, 2000, vec![0; 2000 * 2000 * 3])
}

/// A JPEG whose frame header declares 65000 x 65000 pixels.
fn jpeg_bomb() -> Vec<u8> {
    let mut jpeg = real_jpeg();
    // SOF0 marker: FF C0, length (2), precision (1), height (2), width (2).
    let sof = (0..jpeg.len() - 1)
        .find(|&i| jpeg[i] == 0xFF && jpeg[i + 1] == 0xC0)
        .expect("a baseline JPEG");
    jpeg[sof + 5..sof + 7].copy_from_slice(&65000u16.to_be_bytes());
    jpeg[sof + 7..sof + 9].copy_from_slice(&65000u16.to_be_bytes());
    jpeg
}

/// A PNG that is not an image at all: the signature and then noise.
fn garbage_png() -> Vec<u8> {
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    bytes.extend((0..200u32).map(|i| (i * 131 % 251) as u8));
    bytes
}

/// A JPEG start-of-image marker and then noise.
fn garbage_jpeg() -> Vec<u8> {
    let mut bytes = vec![0xFF, 0xD8, 0xFF, 0xE0];
    bytes.extend((0..200u32).map(|i| (i * 97 % 253) as u8));
    bytes
}

/// The synthetic scene's image and disparity as PNGs of `width` x `height`.
fn scene_pngs(width: usize, height: usize) -> (Vec<u8>, Vec<u8>) {
    let (rgb, disparity) = scene(width, height);
    (
        pixels::encode_rgb_png(width, height, rgb),
        pixels::encode_disparity_png(width, height, &disparity),
    )
}

fn png(data: Vec<u8>) -> ImageData {
    ImageData::Png { data }
}

fn jpeg(data: Vec<u8>) -> ImageData {
    ImageData::Jpeg { data }
}

/// A frame of vehicle `ugv1` with `images`.
fn frame_of(images: FrameImages) -> Frame {
    Frame {
        vehicle: "ugv1".into(),
        seq: 1,
        timestamp_ns: 0,
        camera: CAMERA,
        images,
        overrides: BTreeMap::new(),
    }
}

fn disparity_frame(image: ImageData, disparity: ImageData) -> Frame {
    frame_of(FrameImages::Disparity { image, disparity })
}

/// The scene's raw colour image with `disparity`.
fn with_disparity(disparity: ImageData) -> Frame {
    let mut frame = raw_frame("ugv1", 1, W, H);
    if let FrameImages::Disparity { disparity: d, .. } = &mut frame.images {
        *d = disparity;
    }
    frame
}

/// The scene's raw disparity with `image`.
fn with_image(image: ImageData) -> Frame {
    let mut frame = raw_frame("ugv1", 1, W, H);
    if let FrameImages::Disparity { image: i, .. } = &mut frame.images {
        *i = image;
    }
    frame
}

fn with_camera(camera: Camera) -> Frame {
    Frame {
        camera,
        ..raw_frame("ugv1", 1, W, H)
    }
}

fn with_vehicle(vehicle: &str) -> Frame {
    raw_frame(vehicle, 1, W, H)
}

fn with_override(key: &str, value: ParamValue) -> Frame {
    let mut frame = raw_frame("ugv1", 1, W, H);
    frame.overrides.insert(key.into(), value);
    frame
}

fn uniform_disparity(value: f32) -> ImageData {
    pixels::disparity_f32_le(W, H, &vec![value; W * H])
}

/// A stereo frame of two raw images.
fn stereo(left: ImageData, right: ImageData) -> Frame {
    frame_of(FrameImages::Stereo { left, right })
}

fn rgb8(width: u32, height: u32, len: usize) -> ImageData {
    ImageData::Rgb8 {
        width,
        height,
        data: vec![128; len],
    }
}

/// The frame as CBOR with the byte string `marker` (which must occur once in the
/// encoding, as a byte string of 10 bytes) given a declared length of 2^62 bytes.
fn cbor_with_huge_bytes(frame: &Frame, marker: &[u8; 10]) -> Vec<u8> {
    let body = cbor(frame);
    let mut header = vec![0x40 | 10];
    header.extend_from_slice(marker);
    let at = find(&body, &header).expect("the marker's byte string");
    let mut out = body[..at].to_vec();
    out.push(0x5B);
    out.extend_from_slice(&(1u64 << 62).to_be_bytes());
    out.extend_from_slice(marker);
    out
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// A CBOR frame map with one more (unknown) entry `"x"` nested `depth` arrays deep.
fn cbor_deeply_nested(depth: usize) -> Vec<u8> {
    let mut body = cbor(&raw_frame("ugv1", 1, W, H));
    // A map of up to 23 entries has its count in its first byte.
    assert!((0xA1..0xB7).contains(&body[0]), "a small map");
    body[0] += 1;
    body.extend_from_slice(&[0x61, b'x']);
    body.extend(std::iter::repeat_n(0x81, depth));
    body.push(0x00);
    body
}

/// A CBOR map of the frame's fields in which `overrides` declares 2^32 entries and
/// ends at once.
fn cbor_huge_map() -> Vec<u8> {
    let mut frame = raw_frame("ugv1", 1, W, H);
    frame
        .overrides
        .insert("eps_px".into(), ParamValue::Float(0.5));
    let body = cbor(&frame);
    let key = [&[0x69][..], b"overrides", &[0xA1]].concat();
    let at = find(&body, &key).expect("the overrides map");
    let mut out = body[..at + key.len() - 1].to_vec();
    out.push(0xBB);
    out.extend_from_slice(&(1u64 << 32).to_be_bytes());
    out
}

/// A CBOR frame whose vehicle text declares 2^40 bytes and has five.
fn cbor_huge_text() -> Vec<u8> {
    let body = cbor(&with_vehicle("abcde"));
    let at = find(&body, &[0x65, b'a', b'b', b'c', b'd', b'e']).expect("the vehicle");
    let mut out = body[..at].to_vec();
    out.push(0x7B);
    out.extend_from_slice(&(1u64 << 40).to_be_bytes());
    out.extend_from_slice(b"abcde");
    out
}

/// A CBOR array declaring 2^60 elements, with one.
fn cbor_huge_array() -> Vec<u8> {
    let mut out = vec![0x9B];
    out.extend_from_slice(&(1u64 << 60).to_be_bytes());
    out.push(0x00);
    out
}

// --- HTTP ---------------------------------------------------------------------------------

/// What an HTTP answer was: `STATUS code` for an error body, `200 ok` or `200 degenerate
/// REASON` for a result.
async fn http_outcome(answer: reqwest::Response) -> String {
    let status = answer.status().as_u16();
    let text = within("the answer body", answer.text())
        .await
        .unwrap_or_default();
    let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
        return format!("{status}, not JSON: {text:.80}");
    };
    if let Some(code) = json["error"]["code"].as_str() {
        let message = json["error"]["message"].as_str().unwrap_or_default();
        return checked_message(format!("{status} {code}"), message);
    }
    match (
        json["status"].as_str(),
        json["degenerate"]["reason"].as_str(),
    ) {
        (Some("degenerate"), Some(reason)) => format!("{status} degenerate {reason}"),
        (Some(s), _) => format!("{status} {s}"),
        _ => format!("{status}, neither a result nor an error: {text:.80}"),
    }
}

fn http_error(status: u16, code: &str) -> String {
    format!("{status} {code}")
}

fn degenerate(reason: &str) -> String {
    format!("200 degenerate {reason}")
}

struct HttpCase {
    name: &'static str,
    content_type: &'static str,
    body: Vec<u8>,
    expected: String,
}

fn cbor_case(name: &'static str, frame: &Frame, expected: String) -> HttpCase {
    HttpCase {
        name,
        content_type: "application/cbor",
        body: cbor(frame),
        expected,
    }
}

fn raw_case(name: &'static str, body: Vec<u8>, expected: String) -> HttpCase {
    HttpCase {
        name,
        content_type: "application/cbor",
        body,
        expected,
    }
}

fn http_cbor_cases() -> Vec<HttpCase> {
    let (img, disp) = scene_pngs(W, H);
    let (small_img, _) = scene_pngs(W / 2, H);
    let e400 = || http_error(400, "undecodable");
    let e413 = || http_error(413, "payload_too_large");
    let e422 = || http_error(422, "unprocessable");
    let grey8 = pixels::encode_grey_png(W, H, vec![7; W * H]);
    let huge_bytes = with_image(png(b"0123456789".to_vec()));
    vec![
        cbor_case(
            "truncated PNG image (fixture cut in half)",
            &with_image(png(truncated(real_png()))),
            e400(),
        ),
        cbor_case(
            "PNG image garbled in its data",
            &with_image(png(garbled(real_png()))),
            e400(),
        ),
        cbor_case(
            "garbage after a PNG signature",
            &with_image(png(garbage_png())),
            e400(),
        ),
        cbor_case(
            "truncated JPEG image",
            &with_image(jpeg(truncated(real_jpeg()))),
            e400(),
        ),
        cbor_case(
            "garbage after a JPEG marker",
            &with_image(jpeg(garbage_jpeg())),
            e400(),
        ),
        cbor_case(
            "PNG bytes labelled as JPEG",
            &with_image(jpeg(img.clone())),
            e400(),
        ),
        cbor_case(
            "PNG header declaring 100000x100000",
            &with_image(png(png_bomb())),
            e413(),
        ),
        cbor_case(
            "PNG bomb: 2000x2000 in a small file",
            &with_image(png(png_small_bomb())),
            e413(),
        ),
        cbor_case(
            "JPEG header declaring 65000x65000",
            &with_image(jpeg(jpeg_bomb())),
            e413(),
        ),
        cbor_case("empty PNG", &with_image(png(Vec::new())), e400()),
        cbor_case(
            "zero-size raw image (0x0)",
            &disparity_frame(rgb8(0, 0, 0), uniform_disparity(1.0)),
            e400(),
        ),
        cbor_case(
            "zero-width raw image (0x48)",
            &disparity_frame(rgb8(0, H as u32, 0), uniform_disparity(1.0)),
            e400(),
        ),
        cbor_case(
            "1x1 image and disparity",
            &disparity_frame(rgb8(1, 1, 3), pixels::disparity_f32_le(1, 1, &[5.0])),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "8x8 image, smaller than a 10 px patch",
            &raw_frame("ugv1", 1, 8, 8),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "image and disparity of different sizes",
            &disparity_frame(png(small_img.clone()), png(disp.clone())),
            e422(),
        ),
        cbor_case(
            "stereo pair of different sizes",
            &stereo(png(img.clone()), png(small_img)),
            e422(),
        ),
        cbor_case(
            "8-bit grey PNG as the 16-bit disparity",
            &with_disparity(png(grey8)),
            e400(),
        ),
        cbor_case(
            "RGB PNG as the disparity",
            &with_disparity(png(img.clone())),
            e400(),
        ),
        cbor_case(
            "JPEG as the disparity",
            &with_disparity(jpeg(real_jpeg())),
            e400(),
        ),
        cbor_case(
            "raw RGB as the disparity",
            &with_disparity(rgb8(W as u32, H as u32, W * H * 3)),
            e400(),
        ),
        cbor_case(
            "raw f32 disparity as the colour image",
            &with_image(uniform_disparity(1.0)),
            e400(),
        ),
        cbor_case(
            "all-NaN disparity",
            &with_disparity(uniform_disparity(f32::NAN)),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "all-infinite disparity",
            &with_disparity(uniform_disparity(f32::INFINITY)),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "all-zero disparity",
            &with_disparity(uniform_disparity(0.0)),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "all-negative disparity",
            &with_disparity(uniform_disparity(-3.0)),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "all-zero 16-bit disparity PNG",
            &disparity_frame(
                png(img.clone()),
                png(pixels::encode_disparity_png(W, H, &vec![0.0; W * H])),
            ),
            degenerate("no_near_field"),
        ),
        cbor_case(
            "raw RGB one byte short",
            &with_image(rgb8(W as u32, H as u32, W * H * 3 - 1)),
            e400(),
        ),
        cbor_case(
            "raw RGB one byte long",
            &with_image(rgb8(W as u32, H as u32, W * H * 3 + 1)),
            e400(),
        ),
        cbor_case(
            "raw grey of 2x its declared size",
            &with_image(ImageData::Gray8 {
                width: W as u32,
                height: H as u32,
                data: vec![9; 2 * W * H],
            }),
            e400(),
        ),
        cbor_case(
            "raw f32 disparity not a multiple of 4 bytes",
            &with_disparity(ImageData::DisparityF32Le {
                width: W as u32,
                height: H as u32,
                data: vec![0; W * H * 4 - 2],
            }),
            e400(),
        ),
        cbor_case(
            "raw RGB declaring 100000x100000 with 12 bytes",
            &with_image(rgb8(100_000, 100_000, 12)),
            e413(),
        ),
        cbor_case(
            "raw RGB declaring u32::MAX x u32::MAX",
            &with_image(rgb8(u32::MAX, u32::MAX, 3)),
            e413(),
        ),
        raw_case(
            "CBOR byte string declaring 2^62 bytes",
            cbor_with_huge_bytes(&huge_bytes, b"0123456789"),
            e400(),
        ),
        raw_case("CBOR map declaring 2^32 overrides", cbor_huge_map(), e400()),
        raw_case("CBOR text declaring 2^40 bytes", cbor_huge_text(), e400()),
        raw_case(
            "CBOR array declaring 2^60 elements",
            cbor_huge_array(),
            e400(),
        ),
        raw_case(
            "CBOR nested 100000 arrays deep",
            cbor_deeply_nested(100_000),
            e400(),
        ),
        raw_case(
            "CBOR nested 300 arrays deep",
            cbor_deeply_nested(300),
            e400(),
        ),
        raw_case("empty CBOR body", Vec::new(), e400()),
        raw_case(
            "CBOR frame cut in half",
            truncated(cbor(&raw_frame("ugv1", 1, W, H))),
            e400(),
        ),
        raw_case(
            "CBOR frame with trailing bytes",
            [cbor(&raw_frame("ugv1", 1, W, H)), vec![0]].concat(),
            e400(),
        ),
        raw_case("CBOR text instead of a frame", cbor(&"a frame"), e400()),
        cbor_case(
            "camera focal 0",
            &with_camera(Camera::new(0.0, 0.12)),
            e422(),
        ),
        cbor_case(
            "camera focal negative",
            &with_camera(Camera::new(-500.0, 0.12)),
            e422(),
        ),
        cbor_case(
            "camera focal NaN",
            &with_camera(Camera::new(f64::NAN, 0.12)),
            e422(),
        ),
        cbor_case(
            "camera focal infinite",
            &with_camera(Camera::new(f64::INFINITY, 0.12)),
            e422(),
        ),
        cbor_case(
            "camera baseline 0",
            &with_camera(Camera::new(500.0, 0.0)),
            e422(),
        ),
        cbor_case(
            "camera baseline negative",
            &with_camera(Camera::new(500.0, -0.12)),
            e422(),
        ),
        cbor_case(
            "camera baseline NaN",
            &with_camera(Camera::new(500.0, f64::NAN)),
            e422(),
        ),
        cbor_case(
            "camera baseline -infinite",
            &with_camera(Camera::new(500.0, f64::NEG_INFINITY)),
            e422(),
        ),
        cbor_case(
            "principal point NaN",
            &with_camera(CAMERA.with_principal_point(f64::NAN, f64::NAN)),
            e422(),
        ),
        cbor_case(
            "principal point infinite",
            &with_camera(CAMERA.with_principal_point(f64::INFINITY, 10.0)),
            e422(),
        ),
        cbor_case("vehicle `/`", &with_vehicle("/"), e422()),
        cbor_case("vehicle `a/b`", &with_vehicle("a/b"), e422()),
        cbor_case("vehicle `*`", &with_vehicle("*"), e422()),
        cbor_case("vehicle `**`", &with_vehicle("**"), e422()),
        cbor_case("vehicle `$`", &with_vehicle("$"), e422()),
        cbor_case("vehicle `$*`", &with_vehicle("$*"), e422()),
        cbor_case("vehicle empty", &with_vehicle(""), e422()),
        cbor_case(
            "vehicle of 10 kB",
            &with_vehicle(&"v".repeat(10_000)),
            e422(),
        ),
        cbor_case("vehicle `@admin`", &with_vehicle("@admin"), e422()),
        cbor_case("vehicle with a space", &with_vehicle("ugv 1"), e422()),
        cbor_case("vehicle with a NUL", &with_vehicle("ugv\u{0}1"), e422()),
        cbor_case("vehicle `a?b`, `#`", &with_vehicle("a?b#"), e422()),
        cbor_case(
            "unknown override `no_such_param`",
            &with_override("no_such_param", ParamValue::Integer(1)),
            e422(),
        ),
        cbor_case(
            "override patch_size = 3 (range 4..=64)",
            &with_override("patch_size", ParamValue::Integer(3)),
            e422(),
        ),
        cbor_case(
            "override max_disparity = 33",
            &with_override("max_disparity", ParamValue::Integer(33)),
            e422(),
        ),
        cbor_case(
            "override eps_px = NaN",
            &with_override("eps_px", ParamValue::Float(f64::NAN)),
            e422(),
        ),
        cbor_case(
            "override svm_c = inf",
            &with_override("svm_c", ParamValue::Float(f64::INFINITY)),
            e422(),
        ),
        cbor_case(
            "override labeling = `fancy`",
            &with_override("labeling", ParamValue::Text("fancy".into())),
            e422(),
        ),
        cbor_case(
            "override kernel = true (wrong type)",
            &with_override("kernel", ParamValue::Bool(true)),
            e422(),
        ),
        cbor_case(
            "override ransac_iterations = -1",
            &with_override("ransac_iterations", ParamValue::Integer(-1)),
            e422(),
        ),
        cbor_case(
            "override costmap_resolution_m = 0.001 (too many cells)",
            &with_override("costmap_resolution_m", ParamValue::Float(0.001)),
            e422(),
        ),
        cbor_case(
            "override the operator forbids (svm_gamma)",
            &with_override("svm_gamma", ParamValue::Float(0.5)),
            e422(),
        ),
        HttpCase {
            name: "CBOR frame sent as text/plain",
            content_type: "text/plain",
            body: cbor(&raw_frame("ugv1", 1, W, H)),
            expected: http_error(415, "unsupported_media_type"),
        },
    ]
}

struct MultipartCase {
    name: &'static str,
    form: Form,
    expected: String,
}

const META: &str = r#"{"vehicle": "ugv1", "camera": {"focal_px": 500, "baseline_m": 0.12}}"#;

fn part(data: &[u8], file: &'static str) -> Part {
    Part::bytes(data.to_vec()).file_name(file)
}

fn form(meta: &str, parts: &[(&'static str, &[u8])]) -> Form {
    parts.iter().fold(
        Form::new().text("meta", meta.to_owned()),
        |form, (name, data)| form.part(*name, part(data, "x.png")),
    )
}

fn meta_with(vehicle: &str, camera: &str, overrides: &str) -> String {
    format!(
        r#"{{"vehicle": {}, "camera": {camera}, "overrides": {overrides}}}"#,
        serde_json::to_string(vehicle).unwrap()
    )
}

fn multipart_cases() -> Vec<MultipartCase> {
    let (img, disp) = scene_pngs(W, H);
    let (small_img, _) = scene_pngs(W / 2, H);
    let cam = r#"{"focal_px": 500, "baseline_m": 0.12}"#;
    let pair = |image: &[u8], disparity: &[u8]| {
        vec![("image", image.to_vec()), ("disparity", disparity.to_vec())]
    };
    let with = |meta: &str, parts: Vec<(&'static str, Vec<u8>)>| {
        let refs: Vec<(&'static str, &[u8])> =
            parts.iter().map(|(n, d)| (*n, d.as_slice())).collect();
        form(meta, &refs)
    };
    let e400 = || http_error(400, "undecodable");
    let e413 = || http_error(413, "payload_too_large");
    let e422 = || http_error(422, "unprocessable");
    let case = |name, form, expected| MultipartCase {
        name,
        form,
        expected,
    };
    let grey8 = pixels::encode_grey_png(W, H, vec![7; W * H]);
    let zeros = pixels::encode_disparity_png(W, H, &vec![0.0; W * H]);
    vec![
        case(
            "truncated PNG image part (fixture)",
            with(META, pair(&truncated(real_png()), &disp)),
            e400(),
        ),
        case(
            "truncated JPEG image part",
            with(META, pair(&truncated(real_jpeg()), &disp)),
            e400(),
        ),
        case(
            "garbage JPEG image part",
            with(META, pair(&garbage_jpeg(), &disp)),
            e400(),
        ),
        case(
            "image part neither PNG nor JPEG",
            with(META, pair(b"GIF89a....", &disp)),
            e400(),
        ),
        case("empty image part", with(META, pair(b"", &disp)), e400()),
        case(
            "PNG header declaring 100000x100000",
            with(META, pair(&png_bomb(), &disp)),
            e413(),
        ),
        case(
            "JPEG header declaring 65000x65000",
            with(META, pair(&jpeg_bomb(), &disp)),
            e413(),
        ),
        case(
            "image and disparity of different sizes",
            with(META, pair(&small_img, &disp)),
            e422(),
        ),
        case(
            "8-bit grey PNG as the 16-bit disparity",
            with(META, pair(&img, &grey8)),
            e400(),
        ),
        case(
            "all-zero disparity PNG",
            with(META, pair(&img, &zeros)),
            degenerate("no_near_field"),
        ),
        case(
            "1x1 image and disparity",
            with(
                META,
                pair(
                    &pixels::encode_rgb_png(1, 1, vec![1, 2, 3]),
                    &pixels::encode_disparity_png(1, 1, &[4.0]),
                ),
            ),
            degenerate("no_near_field"),
        ),
        case(
            "no meta part",
            Form::new()
                .part("image", part(&img, "i.png"))
                .part("disparity", part(&disp, "d.png")),
            e422(),
        ),
        case("meta not JSON", with("{vehicle", pair(&img, &disp)), e400()),
        case(
            "meta without a camera",
            with(r#"{"vehicle": "ugv1"}"#, pair(&img, &disp)),
            e400(),
        ),
        case(
            "meta with an unknown field",
            with(
                r#"{"camera": {"focal_px": 500, "baseline_m": 0.12}, "colour": 1}"#,
                pair(&img, &disp),
            ),
            e400(),
        ),
        case(
            "meta focal as text `NaN`",
            with(
                r#"{"camera": {"focal_px": "NaN", "baseline_m": 0.12}}"#,
                pair(&img, &disp),
            ),
            e400(),
        ),
        case(
            "meta focal 1e999 (infinite)",
            with(
                r#"{"camera": {"focal_px": 1e999, "baseline_m": 0.12}}"#,
                pair(&img, &disp),
            ),
            e400(),
        ),
        case(
            "camera focal 0",
            with(
                &meta_with("ugv1", r#"{"focal_px": 0, "baseline_m": 0.12}"#, "{}"),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "camera baseline negative",
            with(
                &meta_with("ugv1", r#"{"focal_px": 500, "baseline_m": -1}"#, "{}"),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "only a left image",
            with(META, vec![("left", img.clone())]),
            e422(),
        ),
        case(
            "both a pair and image + disparity",
            with(
                META,
                vec![
                    ("left", img.clone()),
                    ("right", img.clone()),
                    ("image", img.clone()),
                    ("disparity", disp.clone()),
                ],
            ),
            e422(),
        ),
        case(
            "unknown part `depth`",
            with(
                META,
                vec![
                    ("image", img.clone()),
                    ("disparity", disp.clone()),
                    ("depth", disp.clone()),
                ],
            ),
            e422(),
        ),
        case(
            "vehicle `/`",
            with(&meta_with("/", cam, "{}"), pair(&img, &disp)),
            e422(),
        ),
        case(
            "vehicle `*`",
            with(&meta_with("*", cam, "{}"), pair(&img, &disp)),
            e422(),
        ),
        case(
            "vehicle `$`",
            with(&meta_with("$", cam, "{}"), pair(&img, &disp)),
            e422(),
        ),
        case(
            "vehicle empty",
            with(&meta_with("", cam, "{}"), pair(&img, &disp)),
            e422(),
        ),
        case(
            "vehicle of 10 kB",
            with(
                &meta_with(&"v".repeat(10_000), cam, "{}"),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "unknown override",
            with(
                &meta_with("ugv1", cam, r#"{"warp_speed": 9}"#),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "override sgm_directions = 5",
            with(
                &meta_with("ugv1", cam, r#"{"sgm_directions": 5}"#),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "override memory_models = 0",
            with(
                &meta_with("ugv1", cam, r#"{"memory_models": 0}"#),
                pair(&img, &disp),
            ),
            e422(),
        ),
        case(
            "override as a nested object",
            with(
                &meta_with("ugv1", cam, r#"{"eps_px": {"x": 1}}"#),
                pair(&img, &disp),
            ),
            e400(),
        ),
    ]
}

async fn http_corpus(table: &mut Table, url: &str) {
    let http = reqwest::Client::new();
    for case in http_cbor_cases() {
        let sent = http
            .post(format!("{url}/v1/frames"))
            .header("content-type", case.content_type)
            .body(case.body)
            .send();
        let got = match within(case.name, sent).await {
            Ok(answer) => http_outcome(answer).await,
            Err(e) => format!("transport error: {e}"),
        };
        table.push("HTTP CBOR", case.name, case.expected, got);
    }
    // Not a multipart body at all, though it says so.
    let broken = http
        .post(format!("{url}/v1/frames"))
        .header("content-type", "multipart/form-data; boundary=XyZ")
        .body("--XyZ\r\nContent-Disposition: form-data; name=\"meta\"\r\n\r\n{")
        .send();
    let got = match within("broken multipart", broken).await {
        Ok(answer) => http_outcome(answer).await,
        Err(e) => format!("transport error: {e}"),
    };
    table.push(
        "HTTP multipart",
        "body cut inside its first part",
        http_error(400, "undecodable"),
        got,
    );
    for case in multipart_cases() {
        let sent = http
            .post(format!("{url}/v1/frames"))
            .multipart(case.form)
            .send();
        let got = match within(case.name, sent).await {
            Ok(answer) => http_outcome(answer).await,
            Err(e) => format!("transport error: {e}"),
        };
        table.push("HTTP multipart", case.name, case.expected, got);
    }
}

// --- Zenoh --------------------------------------------------------------------------------

/// The Zenoh cases: key expression, payload, expected outcome (`error CODE`, `ok`,
/// `degenerate REASON`).
fn zenoh_cases(verb: &str) -> Vec<(&'static str, String, Option<Vec<u8>>, String)> {
    let key = |vehicle: &str| format!("farsight/{vehicle}/{verb}");
    let error = |code: &str| format!("error {code}");
    let frame = |f: Frame| Some(cbor(&f));
    let mut mismatch = raw_frame("someone-else", 1, W, H);
    mismatch.seq = 2;
    vec![
        (
            "garbage payload",
            key("ugv1"),
            Some(b"\xff\xfe\xfd".to_vec()),
            error("undecodable"),
        ),
        (
            "truncated PNG image (fixture)",
            key("ugv1"),
            frame(with_image(png(truncated(real_png())))),
            error("undecodable"),
        ),
        (
            "truncated JPEG image",
            key("ugv1"),
            frame(with_image(jpeg(truncated(real_jpeg())))),
            error("undecodable"),
        ),
        (
            "PNG header declaring 100000x100000",
            key("ugv1"),
            frame(with_image(png(png_bomb()))),
            error("payload_too_large"),
        ),
        (
            "payload over max_body_bytes",
            key("ugv1"),
            Some(vec![0; 2 << 20]),
            error("payload_too_large"),
        ),
        (
            "raw RGB one byte short",
            key("ugv1"),
            frame(with_image(rgb8(W as u32, H as u32, W * H * 3 - 1))),
            error("undecodable"),
        ),
        (
            "image and disparity of different sizes",
            key("ugv1"),
            frame(disparity_frame(
                rgb8(W as u32 / 2, H as u32, W * H * 3 / 2),
                uniform_disparity(1.0),
            )),
            error("unprocessable"),
        ),
        (
            "8-bit grey PNG as the disparity",
            key("ugv1"),
            frame(with_disparity(png(pixels::encode_grey_png(
                W,
                H,
                vec![1; W * H],
            )))),
            error("undecodable"),
        ),
        (
            "CBOR nested 100000 arrays deep",
            key("ugv1"),
            Some(cbor_deeply_nested(100_000)),
            error("undecodable"),
        ),
        (
            "CBOR byte string declaring 2^62 bytes",
            key("ugv1"),
            Some(cbor_with_huge_bytes(
                &with_image(png(b"0123456789".to_vec())),
                b"0123456789",
            )),
            error("undecodable"),
        ),
        (
            "camera focal NaN",
            key("ugv1"),
            frame(with_camera(Camera::new(f64::NAN, 0.12))),
            error("unprocessable"),
        ),
        (
            "camera baseline 0",
            key("ugv1"),
            frame(with_camera(Camera::new(500.0, 0.0))),
            error("unprocessable"),
        ),
        (
            "camera focal -infinite",
            key("ugv1"),
            frame(with_camera(Camera::new(f64::NEG_INFINITY, 0.12))),
            error("unprocessable"),
        ),
        (
            "unknown override",
            key("ugv1"),
            frame(with_override("no_such_param", ParamValue::Integer(1))),
            error("unprocessable"),
        ),
        (
            "override patch_size = 65",
            key("ugv1"),
            frame(with_override("patch_size", ParamValue::Integer(65))),
            error("unprocessable"),
        ),
        (
            "frame of another vehicle than its key",
            key("ugv1"),
            frame(mismatch),
            error("unprocessable"),
        ),
        (
            "vehicle `*` on `farsight/*/...`",
            key("*"),
            frame(with_vehicle("*")),
            error("unprocessable"),
        ),
        (
            "vehicle of 10 kB",
            key(&"v".repeat(10_000)),
            frame(with_vehicle(&"v".repeat(10_000))),
            error("unprocessable"),
        ),
        (
            "all-NaN disparity",
            key("ugv1"),
            frame(with_disparity(uniform_disparity(f32::NAN))),
            "degenerate no_near_field".into(),
        ),
    ]
}

fn result_outcome(result: &FrameResult) -> String {
    match &result.degenerate {
        Some(d) => format!(
            "degenerate {}",
            serde_json::to_value(d.reason).unwrap().as_str().unwrap()
        ),
        None => "ok".into(),
    }
}

async fn zenoh_query_corpus(table: &mut Table, client: &farsight_client::zenoh::ZenohClient) {
    let mut cases = zenoh_cases("process");
    cases.push((
        "query without a payload",
        "farsight/ugv1/process".into(),
        None,
        "error unprocessable".into(),
    ));
    for (name, key, payload, expected) in cases {
        let mut get = client.session().get(&key).timeout(Duration::from_secs(10));
        if let Some(payload) = payload {
            get = get.payload(payload);
        }
        let got = match within(name, get).await {
            Err(e) => format!("query failed: {e}"),
            Ok(replies) => match within(name, replies.recv_async()).await {
                Err(_) => "no reply".into(),
                Ok(reply) => match reply.into_result() {
                    Ok(sample) => {
                        match ciborium::from_reader::<FrameResult, _>(
                            sample.payload().to_bytes().as_ref(),
                        ) {
                            Ok(result) => result_outcome(&result),
                            Err(e) => format!("reply not a FrameResult: {e}"),
                        }
                    }
                    Err(error) => match ciborium::from_reader::<ErrorBody, _>(
                        error.payload().to_bytes().as_ref(),
                    ) {
                        Ok(body) => checked_message(
                            format!("error {}", body.error.code),
                            &body.error.message,
                        ),
                        Err(e) => format!("error reply not an ErrorBody: {e}"),
                    },
                },
            },
        };
        table.push("Zenoh query", name, expected, got);
    }
}

/// The errors of `transport` counted so far, by code.
fn error_counts(server: &TestServer, transport: &str) -> BTreeMap<String, u64> {
    let metrics = server.service.state().metrics.render(0, 0, 1);
    let prefix = format!("farsight_errors_total{{transport=\"{transport}\",code=\"");
    metrics
        .lines()
        .filter_map(|line| {
            let rest = line.strip_prefix(&prefix)?;
            let (code, n) = rest.split_once("\"} ")?;
            Some((code.to_owned(), n.parse().ok()?))
        })
        .collect()
}

/// Publishes each case and waits for its outcome: an error counted under
/// `transport="zenoh_pubsub"` (nobody to answer) or a result on the results key.
async fn zenoh_pubsub_corpus(
    table: &mut Table,
    server: &TestServer,
    client: &farsight_client::zenoh::ZenohClient,
) {
    let results = within(
        "results subscriber",
        client
            .session()
            .declare_subscriber("farsight/*/traversability"),
    )
    .await
    .unwrap();
    // Until the routes are up: publish a valid frame until its result arrives.
    within("the first published result", async {
        loop {
            client.publish(&raw_frame("probe", 1, W, H)).await.unwrap();
            if tokio::time::timeout(Duration::from_secs(2), results.recv_async())
                .await
                .is_ok()
            {
                return;
            }
        }
    })
    .await;
    // Until every probe is done and its result is in, then drop those results.
    let state = server.service.state();
    within("the probes done", async {
        while state.pool.in_flight() + state.pool.queue_depth() > 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    while results.try_recv().ok().flatten().is_some() {}
    for (name, key, payload, expected) in zenoh_cases("frame") {
        let before = error_counts(server, "zenoh_pubsub");
        if let Err(e) = within(
            name,
            client.session().put(&key, payload.unwrap_or_default()),
        )
        .await
        {
            table.push(
                "Zenoh pub/sub",
                name,
                expected,
                format!("put refused by zenoh: {e}"),
            );
            continue;
        }
        let outcome = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                let now = error_counts(server, "zenoh_pubsub");
                if let Some((code, _)) = now
                    .iter()
                    .find(|(code, n)| before.get(*code).copied().unwrap_or(0) < **n)
                {
                    return format!("error {code}");
                }
                if let Ok(Some(sample)) = results.try_recv() {
                    return match ciborium::from_reader::<FrameResult, _>(
                        sample.payload().to_bytes().as_ref(),
                    ) {
                        Ok(result) => result_outcome(&result),
                        Err(e) => format!("result not a FrameResult: {e}"),
                    };
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await;
        let got = outcome.unwrap_or_else(|_| "nothing counted or published within 10 s".into());
        table.push("Zenoh pub/sub", name, expected, got);
    }
}

// --- Files for the CLIs and the dataset readers -------------------------------------------

/// A fresh scratch directory under the target directory.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("bad_inputs")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

/// Runs `program` with `args` (bounded); its exit code and everything it printed.
async fn run(program: &'static str, args: Vec<String>) -> (i32, String) {
    let output = within(
        program,
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(program).args(args).output()
        }),
    )
    .await
    .unwrap()
    .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stderr),
        String::from_utf8_lossy(&output.stdout)
    );
    (output.status.code().unwrap_or(-1), text)
}

/// `exit N, says `needle`` when the output has `needle`, else the exit and the output's
/// first line.
fn cli_outcome(code: i32, text: &str, needle: &str) -> String {
    let got = if text.contains(needle) {
        format!("exit {code}, says `{needle}`")
    } else {
        format!("exit {code}: {}", text.lines().next().unwrap_or_default())
    };
    checked_message(got, text)
}

fn says(code: i32, needle: &str) -> String {
    format!("exit {code}, says `{needle}`")
}

const SERVER_BIN: &str = env!("CARGO_BIN_EXE_bad-inputs-farsight-server");
const REPLAY_BIN: &str = env!("CARGO_BIN_EXE_bad-inputs-farsight-replay");

async fn cli_corpus(table: &mut Table) {
    let dir = scratch("cli");
    let (img, disp) = scene_pngs(96, 72);
    let (small_img, small_disp) = scene_pngs(48, 72);
    let p = |name: &str, bytes: &[u8]| write(&dir, name, bytes).display().to_string();
    let image = p("image.png", &img);
    let disparity = p("disp.png", &disp);
    let small = p("small.png", &small_img);
    let _ = p("small-disp.png", &small_disp);
    let truncated_png = p("truncated.png", &truncated(real_png()));
    let truncated_jpg = p("truncated.jpg", &truncated(real_jpeg()));
    let garbage = p("garbage.png", b"this is not an image");
    let bomb = p("bomb.png", &png_bomb());
    let rgb_disparity = p("rgb-disp.png", &img);
    let grey8 = p(
        "grey8.png",
        &pixels::encode_grey_png(96, 72, vec![3; 96 * 72]),
    );
    let zeros = p(
        "zeros.png",
        &pixels::encode_disparity_png(96, 72, &vec![0.0; 96 * 72]),
    );
    let labels = p(
        "labels.png",
        &pixels::encode_grey_png(48, 72, vec![0; 48 * 72]),
    );
    let tiny = p("tiny.png", &pixels::encode_rgb_png(1, 1, vec![1, 2, 3]));
    let tiny_disp = p("tiny-disp.png", &pixels::encode_disparity_png(1, 1, &[4.0]));
    let eight = p(
        "eight.png",
        &pixels::encode_rgb_png(8, 8, vec![90; 8 * 8 * 3]),
    );
    let missing = dir.join("missing.png").display().to_string();

    let run_frame = |image: &str, disparity: &str, extra: &[&str]| {
        let mut args: Vec<String> = ["run-frame", "--image", image, "--disparity", disparity]
            .iter()
            .map(|s| s.to_string())
            .collect();
        if !extra.iter().any(|a| a.starts_with("--focal")) {
            args.extend(["--focal".into(), "500".into()]);
        }
        if !extra.iter().any(|a| a.starts_with("--baseline")) {
            args.extend(["--baseline".into(), "0.12".into()]);
        }
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    // `run-frame --right`: a stereo pair instead of image + disparity.
    let run_pair = |left: &str, right: &str, extra: &[&str]| {
        let mut args: Vec<String> = [
            "run-frame",
            "--image",
            left,
            "--right",
            right,
            "--focal",
            "500",
            "--baseline",
            "0.12",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let tsukuba = |name: &str| format!("{FIXTURES}/stereo/middlebury/tsukuba/{name}");
    let disparity_cmd = |left: &str, right: &str, extra: &[&str]| {
        let out = dir.join("out.png").display().to_string();
        let mut args: Vec<String> = vec![
            "disparity".into(),
            left.into(),
            right.into(),
            "-o".into(),
            out,
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let cases: Vec<(&str, &'static str, Vec<String>, String)> = vec![
        (
            "run-frame: image file missing",
            SERVER_BIN,
            run_frame(&missing, &disparity, &[]),
            says(1, "missing.png"),
        ),
        (
            "run-frame: truncated PNG image (fixture)",
            SERVER_BIN,
            run_frame(&truncated_png, &disparity, &[]),
            says(1, "truncated.png"),
        ),
        (
            "run-frame: truncated JPEG image",
            SERVER_BIN,
            run_frame(&truncated_jpg, &disparity, &[]),
            says(1, "truncated.jpg"),
        ),
        (
            "run-frame: image not PNG or JPEG",
            SERVER_BIN,
            run_frame(&garbage, &disparity, &[]),
            says(1, "garbage.png"),
        ),
        (
            "run-frame: PNG header declaring 100000x100000",
            SERVER_BIN,
            run_frame(&bomb, &disparity, &[]),
            says(1, "bomb.png"),
        ),
        (
            "run-frame: 8-bit PNG as the 16-bit disparity",
            SERVER_BIN,
            run_frame(&image, &grey8, &[]),
            says(1, "grey8.png"),
        ),
        (
            "run-frame: RGB PNG as the disparity",
            SERVER_BIN,
            run_frame(&image, &rgb_disparity, &[]),
            says(1, "rgb-disp.png"),
        ),
        (
            "run-frame: disparity file missing",
            SERVER_BIN,
            run_frame(&image, &missing, &[]),
            says(1, "missing.png"),
        ),
        (
            "run-frame: image and disparity of different sizes",
            SERVER_BIN,
            run_frame(&small, &disparity, &[]),
            says(1, "small.png"),
        ),
        (
            "run-frame: labels of another size",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--labels", labels.as_str()]),
            says(1, "labels.png"),
        ),
        (
            "run-frame: labels not a PNG",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--labels", garbage.as_str()]),
            says(1, "garbage.png"),
        ),
        (
            "run-frame: all-zero disparity",
            SERVER_BIN,
            run_frame(&image, &zeros, &[]),
            says(0, "status: degenerate (no_near_field"),
        ),
        (
            "run-frame: 1x1 image",
            SERVER_BIN,
            run_frame(&tiny, &tiny_disp, &[]),
            says(0, "status: degenerate (no_near_field"),
        ),
        (
            "run-frame: --focal 0",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--focal", "0"]),
            says(1, "invalid camera"),
        ),
        (
            "run-frame: --focal NaN",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--focal", "NaN"]),
            says(1, "invalid camera"),
        ),
        (
            "run-frame: --baseline=-0.5",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--baseline=-0.5"]),
            says(1, "invalid camera"),
        ),
        (
            "run-frame: --baseline inf",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--baseline", "inf"]),
            says(1, "invalid camera"),
        ),
        (
            "run-frame: --cx NaN --cy NaN",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--cx", "NaN", "--cy", "NaN"]),
            says(1, "invalid camera"),
        ),
        (
            "run-frame: --focal abc",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--focal=abc"]),
            says(2, "--focal"),
        ),
        (
            "run-frame: --set no_such_param=1",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--set", "no_such_param=1"]),
            says(1, "no_such_param"),
        ),
        (
            "run-frame: --set patch_size=3",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--set", "patch_size=3"]),
            says(1, "patch_size"),
        ),
        (
            "run-frame: --set without `=`",
            SERVER_BIN,
            run_frame(&image, &disparity, &["--set", "patch_size"]),
            says(1, "patch_size"),
        ),
        (
            "run-frame --right: right file missing",
            SERVER_BIN,
            run_pair(&image, &missing, &[]),
            says(1, "missing.png"),
        ),
        (
            "run-frame --right: right not PNG or JPEG",
            SERVER_BIN,
            run_pair(&image, &garbage, &[]),
            says(1, "garbage.png"),
        ),
        (
            "run-frame --right: truncated PNG right (fixture)",
            SERVER_BIN,
            run_pair(&image, &truncated_png, &[]),
            says(1, "truncated.png"),
        ),
        (
            "run-frame --right: pair of different sizes",
            SERVER_BIN,
            run_pair(&image, &small, &[]),
            says(1, "small.png"),
        ),
        (
            "run-frame --right: PNG header declaring 100000x100000 (left)",
            SERVER_BIN,
            run_pair(&bomb, &image, &[]),
            says(1, "bomb.png"),
        ),
        (
            "run-frame: --right and --disparity together",
            SERVER_BIN,
            run_pair(&image, &image, &["--disparity", disparity.as_str()]),
            says(2, "--right"),
        ),
        (
            "run-frame: neither --disparity nor --right",
            SERVER_BIN,
            [
                "run-frame",
                "--image",
                &image,
                "--focal",
                "500",
                "--baseline",
                "0.12",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            says(2, "--disparity"),
        ),
        (
            "run-frame --right: the Tsukuba pair (fixture)",
            SERVER_BIN,
            run_pair(&tsukuba("im3.png"), &tsukuba("im4.png"), &[]),
            says(0, "status: ok"),
        ),
        (
            "disparity: left file missing",
            SERVER_BIN,
            disparity_cmd(&missing, &image, &[]),
            says(1, "missing.png"),
        ),
        (
            "disparity: left not an image",
            SERVER_BIN,
            disparity_cmd(&garbage, &image, &[]),
            says(1, "garbage.png"),
        ),
        (
            "disparity: truncated PNG left (fixture)",
            SERVER_BIN,
            disparity_cmd(&truncated_png, &image, &[]),
            says(1, "truncated.png"),
        ),
        (
            "disparity: PNG header declaring 100000x100000",
            SERVER_BIN,
            disparity_cmd(&image, &bomb, &[]),
            says(1, "bomb.png"),
        ),
        (
            "disparity: pair of different sizes",
            SERVER_BIN,
            disparity_cmd(&image, &small, &[]),
            says(1, "small.png"),
        ),
        (
            "disparity: 1x1 pair",
            SERVER_BIN,
            disparity_cmd(&tiny, &tiny, &["--json"]),
            says(0, "median_ms"),
        ),
        (
            "disparity: 8x8 pair (narrower than the search)",
            SERVER_BIN,
            disparity_cmd(&eight, &eight, &["--json"]),
            says(0, "median_ms"),
        ),
        (
            "disparity: --max-disp 33",
            SERVER_BIN,
            disparity_cmd(&image, &image, &["--max-disp", "33"]),
            says(1, "max_disparity"),
        ),
        (
            "disparity: --set sgm_p1=0",
            SERVER_BIN,
            disparity_cmd(&image, &image, &["--set", "sgm_p1=0"]),
            says(1, "sgm_p1"),
        ),
    ];
    for (name, program, args, expected) in cases {
        let (code, text) = run(program, args).await;
        let needle = expected.split('`').nth(1).unwrap_or_default().to_owned();
        table.push("CLI", name, expected, cli_outcome(code, &text, &needle));
    }

    // farsight-replay on broken datasets (in-process: no server needed).
    let replay = |dataset: &Path, extra: &[&str]| {
        let mut args = vec![dataset.display().to_string(), "--no-progress".into()];
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let toml_dir = scratch("replay-toml");
    write(&toml_dir, "dataset.toml", b"name = \"broken\"\n[camera\n");
    let focal_dir = scratch("replay-focal");
    write(
        &focal_dir,
        "dataset.toml",
        b"name = \"f\"\n[camera]\nfocal_px = 0.0\nbaseline_m = 0.12\n",
    );
    let png_dir = scratch("replay-png");
    write(
        &png_dir,
        "dataset.toml",
        b"name = \"p\"\n[camera]\nfocal_px = 500.0\nbaseline_m = 0.12\n",
    );
    write(&png_dir, "000000.left.png", &real_png()[..24]);
    write(&png_dir, "000000.disp.png", &disp);
    let lagr_dir = scratch("replay-lagr");
    write(
        &lagr_dir,
        "frame001.mat",
        b"MATLAB 5.0 MAT-file, but only this",
    );
    let nowhere = dir.join("no-such-dataset");
    let lagr_fixture = Path::new(FIXTURES).join("lagr/labeled_lagr_data_640x480_DS1A");
    let cases: Vec<(&str, Vec<String>, String)> = vec![
        (
            "replay: dataset path missing",
            replay(&nowhere, &[]),
            says(1, "no-such-dataset"),
        ),
        (
            "replay: dataset.toml not TOML",
            replay(&toml_dir, &[]),
            says(1, "dataset.toml"),
        ),
        (
            "replay: dataset.toml focal 0",
            replay(&focal_dir, &[]),
            says(1, "dataset.toml"),
        ),
        (
            "replay: left PNG cut in its header",
            replay(&png_dir, &[]),
            says(1, "000000.left.png"),
        ),
        (
            "replay: LAGR file not a MAT-file",
            replay(&lagr_dir, &[]),
            says(1, "frame001.mat"),
        ),
        (
            "replay: --lagr-focal-px 0",
            replay(&lagr_fixture, &["--lagr-focal-px", "0", "--frames", "1"]),
            says(1, "LAGR camera"),
        ),
        (
            "replay: --lagr-baseline-m NaN",
            replay(
                &lagr_fixture,
                &["--lagr-baseline-m", "NaN", "--frames", "1"],
            ),
            says(1, "LAGR camera"),
        ),
        (
            "replay: --lagr-focal-px inf",
            replay(&lagr_fixture, &["--lagr-focal-px", "inf", "--frames", "1"]),
            says(1, "LAGR camera"),
        ),
        (
            "replay: --lagr-cx-px NaN",
            replay(
                &lagr_fixture,
                &["--lagr-cx-px", "NaN", "--lagr-cy-px", "10", "--frames", "1"],
            ),
            says(1, "LAGR camera"),
        ),
        (
            "replay: --set no_such_param=1",
            replay(&png_dir, &["--set", "no_such_param=1"]),
            says(1, "no_such_param"),
        ),
    ];
    for (name, args, expected) in cases {
        let (code, text) = run(REPLAY_BIN, args).await;
        let needle = expected.split('`').nth(1).unwrap_or_default().to_owned();
        table.push("CLI", name, expected, cli_outcome(code, &text, &needle));
    }
}

// --- Dataset readers ----------------------------------------------------------------------

/// A little-endian, uncompressed MAT-file of `(name, class, dims, values)` arrays, values
/// stored as doubles (class 6 double, 9 uint8, 4 char).
fn mat_file(arrays: &[(&str, u32, &[i32], Vec<f64>)]) -> Vec<u8> {
    fn element(out: &mut Vec<u8>, kind: u32, data: &[u8]) {
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
        out.resize(out.len().div_ceil(8) * 8, 0);
    }
    let mut out = vec![b' '; 116];
    out[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for (name, class, dims, values) in arrays {
        let mut matrix = Vec::new();
        element(
            &mut matrix,
            6,
            &[&class.to_le_bytes()[..], &[0; 4]].concat(),
        );
        let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
        element(&mut matrix, 5, &dims);
        element(&mut matrix, 1, name.as_bytes());
        let values: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        element(&mut matrix, 9, &values);
        element(&mut out, 14, &matrix);
    }
    out
}

/// `Format, names FILE` / `Io, names FILE` / `OutOfRange` for a dataset error.
fn dataset_outcome(error: &DatasetError, file: &str) -> String {
    let kind = match error {
        DatasetError::Io { .. } => "Io",
        DatasetError::Format { .. } => "Format",
        DatasetError::OutOfRange { .. } => return "OutOfRange".into(),
    };
    let message = error.to_string();
    let got = if message.contains(file) {
        format!("{kind}, names {file}")
    } else {
        format!("{kind}: {message}")
    };
    checked_message(got, &message)
}

/// Opens a dataset with `open` and reads frame 0 (and its reference disparity): the
/// first error, `ok`, or the panic.
fn read_first<D: Dataset>(open: impl FnOnce() -> Result<D, DatasetError>, file: &str) -> String {
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        open().and_then(|mut d| {
            d.frame(0)?;
            d.reference_disparity(0)?;
            Ok(())
        })
    }));
    match outcome {
        Ok(Ok(())) => "ok".into(),
        Ok(Err(e)) => dataset_outcome(&e, file),
        Err(panic) => format!(
            "panic: {}",
            panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default()
        ),
    }
}

fn dataset_corpus(table: &mut Table) {
    let lagr = |name: &str, files: &[(&str, Vec<u8>)]| {
        let dir = scratch(&format!("lagr-{name}"));
        for (file, bytes) in files {
            write(&dir, file, bytes);
        }
        dir
    };
    let formats = |file: &str| format!("Format, names {file}");
    let real_mat = fixture("lagr/labeled_lagr_data_640x480_DS1A/frame001.mat");
    let n = 4 * 3 * 3;
    let image = |dims: &'static [i32], count: usize| ("im_rgb", 9, dims, vec![100.0; count]);
    let disp = |dims: &'static [i32], count: usize| ("im_disparity", 6, dims, vec![2.0; count]);
    let mut lagr_cases: Vec<(&str, PathBuf, &str, String)> = vec![
        (
            "LAGR: file shorter than the header",
            lagr("short", &[("frame001.mat", b"MATLAB".to_vec())]),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: no endian indicator",
            lagr("endian", &[("frame001.mat", vec![b' '; 200])]),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: fixture cut at 5000 bytes",
            lagr("cut", &[("frame001.mat", real_mat[..5000].to_vec())]),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: fixture garbled in its compressed data",
            lagr("garbled", &[("frame001.mat", garbled(real_mat.clone()))]),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: no `im_disparity` array",
            lagr(
                "nodisp",
                &[("frame001.mat", mat_file(&[image(&[4, 3, 3], n)]))],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: `im_rgb` of 2 dimensions",
            lagr(
                "dims",
                &[(
                    "frame001.mat",
                    mat_file(&[image(&[4, 3], 12), disp(&[4, 3], 12)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: zero-size image (0 x 0 x 3)",
            lagr(
                "empty",
                &[(
                    "frame001.mat",
                    mat_file(&[image(&[0, 0, 3], 0), disp(&[0, 0], 0)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: disparity of another size",
            lagr(
                "size",
                &[(
                    "frame001.mat",
                    mat_file(&[image(&[4, 3, 3], n), disp(&[3, 4], 12)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: fewer values than dims",
            lagr(
                "count",
                &[(
                    "frame001.mat",
                    mat_file(&[image(&[4, 3, 3], 10), disp(&[4, 3], 12)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: image a char array",
            lagr(
                "char",
                &[(
                    "frame001.mat",
                    mat_file(&[("im_rgb", 4, &[4, 3, 3], vec![65.0; n]), disp(&[4, 3], 12)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: negative dimension",
            lagr(
                "negative",
                &[(
                    "frame001.mat",
                    mat_file(&[image(&[-4, 3, 3], 0), disp(&[4, 3], 12)]),
                )],
            ),
            "frame001.mat",
            formats("frame001.mat"),
        ),
        (
            "LAGR: folder without .mat files",
            lagr("nofiles", &[("readme.txt", b"hi".to_vec())]),
            "lagr-nofiles",
            formats("lagr-nofiles"),
        ),
    ];
    let missing = scratch("lagr-missing").join("gone");
    lagr_cases.push((
        "LAGR: folder missing",
        missing,
        "gone",
        "Io, names gone".into(),
    ));
    for (name, dir, file, expected) in lagr_cases {
        let got = read_first(|| LagrDataset::open(&dir, LAGR_DEFAULT_CAMERA), file);
        table.push("dataset reader", name, expected, got);
    }
    let one = lagr(
        "one",
        &[(
            "frame001.mat",
            mat_file(&[image(&[4, 3, 3], n), disp(&[4, 3], 12)]),
        )],
    );
    let got =
        match LagrDataset::open(&one, LAGR_DEFAULT_CAMERA).and_then(|mut d| d.frame(1).map(drop)) {
            Ok(()) => "ok".into(),
            Err(e) => dataset_outcome(&e, ""),
        };
    table.push(
        "dataset reader",
        "LAGR: frame index past the end",
        "OutOfRange".into(),
        got,
    );

    // `dir` datasets.
    let (img, disparity) = scene_pngs(W, H);
    let (small, small_disp) = scene_pngs(W / 2, H);
    let toml =
        |camera: &str, pipeline: &str| format!("name = \"d\"\n[camera]\n{camera}\n{pipeline}");
    let good_camera = "focal_px = 500.0\nbaseline_m = 0.12";
    let manifest = toml(good_camera, "");
    let dir_case = |name: &str, files: Vec<(&str, Vec<u8>)>| {
        let dir = scratch(&format!("dir-{name}"));
        for (file, bytes) in files {
            write(&dir, file, &bytes);
        }
        dir
    };
    let m = |text: &str| ("dataset.toml", text.as_bytes().to_vec());
    let frame = |left: &[u8], disp: &[u8]| {
        vec![
            ("000000.left.png", left.to_vec()),
            ("000000.disp.png", disp.to_vec()),
        ]
    };
    let with_manifest = |text: &str, mut files: Vec<(&'static str, Vec<u8>)>| {
        files.push(("dataset.toml", text.as_bytes().to_vec()));
        files
    };
    let grey8 = pixels::encode_grey_png(W, H, vec![5; W * H]);
    // (case, the directory's files, the file the error must name, the expected outcome)
    type DirCase<'a> = (&'a str, Vec<(&'a str, Vec<u8>)>, &'a str, String);
    let dir_cases: Vec<DirCase> = vec![
        (
            "dir: no dataset.toml",
            frame(&img, &disparity),
            "dataset.toml",
            "Io, names dataset.toml".into(),
        ),
        (
            "dir: dataset.toml not TOML",
            vec![m("name = [")],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: dataset.toml unknown field",
            vec![m(&format!("speed = 3\n{manifest}"))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: dataset.toml without a camera",
            vec![m("name = \"d\"\n")],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: focal 0",
            vec![m(&toml("focal_px = 0.0\nbaseline_m = 0.12", ""))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: focal negative",
            vec![m(&toml("focal_px = -500.0\nbaseline_m = 0.12", ""))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: focal nan",
            vec![m(&toml("focal_px = nan\nbaseline_m = 0.12", ""))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: focal inf",
            vec![m(&toml("focal_px = inf\nbaseline_m = 0.12", ""))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: baseline inf",
            vec![m(&toml("focal_px = 500.0\nbaseline_m = inf", ""))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: principal point nan",
            vec![m(&toml(
                "focal_px = 500.0\nbaseline_m = 0.12\ncx_px = nan\ncy_px = 3.0",
                "",
            ))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: unknown pipeline parameter",
            vec![m(&toml(good_camera, "[pipeline]\nwarp = 1\n"))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: pipeline patch_size = 3",
            vec![m(&toml(good_camera, "[pipeline]\npatch_size = 3\n"))],
            "dataset.toml",
            formats("dataset.toml"),
        ),
        (
            "dir: left PNG cut in its header (fixture)",
            with_manifest(&manifest, frame(&real_png()[..20], &disparity)),
            "000000.left.png",
            formats("000000.left.png"),
        ),
        (
            "dir: left not a PNG",
            with_manifest(&manifest, frame(b"GIF89a", &disparity)),
            "000000.left.png",
            formats("000000.left.png"),
        ),
        (
            "dir: disparity of another size",
            with_manifest(&manifest, frame(&img, &small_disp)),
            "000000.disp.png",
            formats("000000.disp.png"),
        ),
        (
            "dir: right image of another size",
            with_manifest(
                &manifest,
                vec![
                    ("000000.left.png", img.clone()),
                    ("000000.right.png", small.clone()),
                ],
            ),
            "000000.right.png",
            formats("000000.right.png"),
        ),
        (
            "dir: neither right nor disparity",
            with_manifest(&manifest, vec![("000000.left.png", img.clone())]),
            "000000",
            formats("000000"),
        ),
        (
            "dir: labels of another size",
            with_manifest(
                &manifest,
                [
                    frame(&img, &disparity),
                    vec![(
                        "000000.labels.png",
                        pixels::encode_grey_png(W / 2, H, vec![0; W * H / 2]),
                    )],
                ]
                .concat(),
            ),
            "000000.labels.png",
            formats("000000.labels.png"),
        ),
        (
            "dir: labels PNG header declaring 100000x100000",
            with_manifest(
                &manifest,
                [
                    frame(&img, &disparity),
                    vec![("000000.labels.png", png_bomb())],
                ]
                .concat(),
            ),
            "000000.labels.png",
            formats("000000.labels.png"),
        ),
        (
            "dir: labels truncated",
            with_manifest(
                &manifest,
                [
                    frame(&img, &disparity),
                    vec![(
                        "000000.labels.png",
                        truncated(pixels::encode_grey_png(W, H, vec![1; W * H])),
                    )],
                ]
                .concat(),
            ),
            "000000.labels.png",
            formats("000000.labels.png"),
        ),
        (
            "dir: 8-bit ground-truth disparity of a stereo pair",
            with_manifest(
                &manifest,
                vec![
                    ("000000.left.png", img.clone()),
                    ("000000.right.png", img.clone()),
                    ("000000.disp.png", grey8),
                ],
            ),
            "000000.disp.png",
            formats("000000.disp.png"),
        ),
    ];
    for (name, files, file, expected) in dir_cases {
        let dir = dir_case(
            name.trim_start_matches("dir: ").replace(' ', "-").as_str(),
            files,
        );
        let got = read_first(|| DirDataset::open(&dir), file);
        table.push("dataset reader", name, expected, got);
    }
    let dir = dir_case("index", with_manifest(&manifest, frame(&img, &disparity)));
    let got = match DirDataset::open(&dir).and_then(|mut d| d.frame(7).map(drop)) {
        Ok(()) => "ok".into(),
        Err(e) => dataset_outcome(&e, ""),
    };
    table.push(
        "dataset reader",
        "dir: frame index past the end",
        "OutOfRange".into(),
        got,
    );
}

// --- The test -------------------------------------------------------------------------------

#[tokio::test(flavor = "multi_thread")]
async fn every_bad_input_gets_a_typed_refusal_and_the_server_keeps_serving() {
    let (mut config, endpoint) = with_zenoh_listener(test_config(2));
    config.max_pixels = MAX_PIXELS;
    config.max_body_bytes = 1 << 20;
    config.client_overrides.retain(|name| name != "svm_gamma");
    let server = start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint.clone()),
    )
    .await;
    let url = server.url();
    let mut table = Table::default();

    http_corpus(&mut table, &url).await;
    let client = zenoh_client(&endpoint, Duration::from_secs(20)).await;
    zenoh_query_corpus(&mut table, &client).await;
    zenoh_pubsub_corpus(&mut table, &server, &client).await;
    cli_corpus(&mut table).await;
    dataset_corpus(&mut table);

    // After all that, the server still serves: /healthz, and a valid frame over each
    // transport gives exactly the in-process result.
    let http = reqwest::Client::new();
    let health = within("healthz", http.get(format!("{url}/healthz")).send()).await;
    let got = match health {
        Ok(answer) => answer.status().as_u16().to_string(),
        Err(e) => format!("transport error: {e}"),
    };
    table.push("after the corpus", "GET /healthz", "200".into(), got);
    let frame = png_frame("ugv1", 99, 160, 120);
    let expected = in_process(&frame);
    let http_client = farsight_client::http::HttpClient::new(&url).unwrap();
    let got = match within("valid frame over HTTP", http_client.process(&frame)).await {
        Ok(result) if untimed(result.clone()) == expected => "the in-process result".into(),
        Ok(result) => format!("a different result: {}", result_outcome(&result)),
        Err(e) => format!("error: {e}"),
    };
    table.push(
        "after the corpus",
        "a valid 160x120 frame over HTTP",
        "the in-process result".into(),
        got,
    );
    let got = match within("valid frame over Zenoh", client.process(&frame)).await {
        Ok(result) if untimed(result.clone()) == expected => "the in-process result".into(),
        Ok(result) => format!("a different result: {}", result_outcome(&result)),
        Err(e) => format!("error: {e}"),
    };
    table.push(
        "after the corpus",
        "a valid 160x120 frame over a Zenoh query",
        "the in-process result".into(),
        got,
    );

    let markdown = table.markdown();
    println!("{markdown}");
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bad_inputs.md");
    std::fs::write(&path, &markdown).unwrap();
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for row in &table.rows {
        *counts.entry(row.entry).or_default() += 1;
    }
    println!(
        "cases per entry point: {counts:?}; table written to {}",
        path.display()
    );

    within("client close", client.close()).await.unwrap();
    server.shutdown().await;

    let failures: Vec<String> = table
        .rows
        .iter()
        .filter(|r| r.expected != r.got)
        .map(|r| {
            format!(
                "{} / {}: expected `{}`, got `{}`",
                r.entry, r.input, r.expected, r.got
            )
        })
        .collect();
    assert!(
        table.rows.len() >= 60,
        "the corpus has {} cases",
        table.rows.len()
    );
    assert!(
        failures.is_empty(),
        "{} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
