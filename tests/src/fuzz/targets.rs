//! The fuzz targets: the decoders that read bytes from the network or from files.
//!
//! | target | code under test | input |
//! |---|---|---|
//! | `cbor_frame` | `codec::frame_from_cbor` then `codec::check_pixels` (HTTP CBOR bodies, Zenoh payloads) | a CBOR body |
//! | `multipart` | `codec::frame_from_multipart` then `check_pixels` | a `multipart/form-data` body, boundary [`BOUNDARY`] |
//! | `http_router` | the real axum router (`http::app`) through `tower::ServiceExt::oneshot`, an echo processor behind it | byte 0: bit 0 multipart (else CBOR), bit 1 `Accept: application/cbor`; then the body |
//! | `pixels` | `pixels::decode_rgb`, `decode_disparity`, `decode_labels` with a pixel bound | a PNG or JPEG file (by signature), else raw: kind byte, width and height as u32 LE, data |
//! | `lagr_mat` | `mat::read_arrays` and `lagr::parse_lagr` | a MAT-file |
//!
//! Each asserts more than "no panic": errors are the typed ones (an undecodable body is a
//! 400-class `ApiError`, never a 500), decoded sizes match what was declared and stay
//! within the pixel bound, and the runner checks the heap and the time.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use arbitrary::Unstructured;
use axum::body::{Body, Bytes};
use axum::http::{Request, StatusCode, header};
use farsight_client::datasets::{lagr, mat};
use farsight_proto::{Camera, Frame, FrameImages, ImageData, ParamValue, Params, pixels};
use farsight_server::service::codec::{check_pixels, frame_from_cbor, frame_from_multipart};
use farsight_server::service::workers::{Processor, ProcessorFactory};
use farsight_server::service::{ApiError, ErrorCode, ServiceState};
use tower::ServiceExt;

use super::{Outcome, Target, label};
use crate::{all_ground_result, cbor, png_frame, raw_frame, test_config};

/// The multipart boundary of the `multipart` and `http_router` inputs.
pub const BOUNDARY: &str = "FARSIGHTFUZZ";

/// The pixel bound of the `pixels` target (1 MiP: the KITTI fixtures are 0.47 MP).
pub const MAX_PIXELS: u64 = 1 << 20;

const MIB: usize = 1 << 20;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn fixture(path: &str) -> Vec<u8> {
    let path = fixtures().join(path);
    std::fs::read(&path).unwrap_or_else(|e| panic!("fixture {}: {e}", path.display()))
}

const TSUKUBA_LEFT: &str = "stereo/middlebury/tsukuba/im3.png";
const TSUKUBA_RIGHT: &str = "stereo/middlebury/tsukuba/im4.png";
const VENUS_LEFT: &str = "stereo/middlebury/venus/im2.png";
const KITTI_IMAGE: &str = "stereo/kitti2015/image_2/000000_10.png";
const KITTI_DISPARITY: &str = "stereo/kitti2015/disp_occ_0/000000_10.png";
const LAGR_1: &str = "lagr/labeled_lagr_data_640x480_DS1A/frame001.mat";
const LAGR_2: &str = "lagr/labeled_lagr_data_640x480_DS1A/frame002.mat";

/// Every target, with seeds loaded (`large`: the fixtures over 1 MB too).
pub fn all(large: bool) -> Vec<Target> {
    vec![
        cbor_frame(large),
        multipart(large),
        http_router(),
        pixels_target(large),
        lagr_mat(large),
    ]
}

fn api_label(e: &ApiError) -> Outcome {
    label(&format!("err:{}", e.code.as_str()), &e.message)
}

/// The decoded frame's shape, and whether `check_pixels` (the admission's size check,
/// headers only) passes it.
fn frame_label(frame: &Frame) -> Outcome {
    let kind = match &frame.images {
        FrameImages::Stereo { left, right } => {
            format!("stereo {}+{}", left.format_name(), right.format_name())
        }
        FrameImages::Disparity { image, disparity } => {
            format!(
                "disparity {}+{}",
                image.format_name(),
                disparity.format_name()
            )
        }
    };
    match check_pixels(frame, farsight_proto::pixels::DEFAULT_MAX_PIXELS) {
        Ok(()) => format!("ok:{kind}"),
        Err(e) => {
            assert!(
                matches!(e.code, ErrorCode::Undecodable | ErrorCode::PayloadTooLarge),
                "check_pixels refused with {e:?}"
            );
            label(&format!("ok:{kind} then {}", e.code.as_str()), &e.message)
        }
    }
}

// ---------------------------------------------------------------------------------------
// CBOR frames.

fn stereo_frame(left: ImageData, right: ImageData) -> Frame {
    Frame {
        vehicle: "ugv1".into(),
        seq: 7,
        timestamp_ns: 1_700_000_000_000_000_000,
        camera: Camera::new(721.5377, 0.5327),
        images: FrameImages::Stereo { left, right },
        overrides: [
            ("memory".to_string(), ParamValue::Text("last".into())),
            ("ransac_iterations".to_string(), ParamValue::Integer(200)),
            ("svm_c".to_string(), ParamValue::Float(0.5)),
            ("labeling".to_string(), ParamValue::Text("basic".into())),
        ]
        .into_iter()
        .collect(),
    }
}

fn cbor_seeds(large: bool) -> Vec<Vec<u8>> {
    let mut small = png_frame("ugv1", 1, 32, 24);
    small.camera.cx_px = Some(15.5);
    small.camera.cy_px = Some(11.0);
    let mut seeds = vec![
        cbor(&small),
        cbor(&raw_frame("ugv2", 2, 16, 12)),
        cbor(&stereo_frame(
            ImageData::Jpeg {
                data: pixels::encode_rgb_jpeg(16, 16, &[90; 16 * 16 * 3], 80),
            },
            ImageData::Png {
                data: pixels::encode_grey_png(16, 16, vec![7; 256]),
            },
        )),
        cbor(&stereo_frame(
            ImageData::Png {
                data: fixture(TSUKUBA_LEFT),
            },
            ImageData::Png {
                data: fixture(TSUKUBA_RIGHT),
            },
        )),
    ];
    if large {
        let mut kitti = stereo_frame(
            ImageData::Png { data: Vec::new() },
            ImageData::Png { data: Vec::new() },
        );
        kitti.images = FrameImages::Disparity {
            image: ImageData::Png {
                data: fixture(KITTI_IMAGE),
            },
            disparity: ImageData::Png {
                data: fixture(KITTI_DISPARITY),
            },
        };
        seeds.push(cbor(&kitti));
    }
    seeds
}

fn cbor_dict() -> Vec<Vec<u8>> {
    let mut dict: Vec<Vec<u8>> = vec![
        // Byte string, text, array and map heads declaring 2^64-1 and 2^32-1 items.
        vec![0x5b, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        vec![0x5a, 0xff, 0xff, 0xff, 0xff],
        vec![0x7b, 0x7f, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        vec![0x9b, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        vec![0x9a, 0xff, 0xff, 0xff, 0xff],
        vec![0xbb, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        // Indefinite-length heads and the break.
        vec![0x5f],
        vec![0x9f],
        vec![0xbf],
        vec![0xff],
        // Tags, half-float NaN and infinity, undefined.
        vec![0xc2],
        vec![0xd9, 0xd9, 0xf7],
        vec![0xf9, 0x7e, 0x00],
        vec![0xf9, 0x7c, 0x00],
        vec![0xf7],
        // 64-bit integers at the edges.
        vec![0x1b, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        vec![0x3b, 0x7f, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        // Deep nesting.
        vec![0x81; 300],
    ];
    for key in [
        "format",
        "png",
        "jpeg",
        "rgb8",
        "gray8",
        "disparity_f32_le",
        "data",
        "width",
        "height",
        "images",
        "stereo",
        "disparity",
        "left",
        "camera",
        "focal_px",
        "cx_px",
        "overrides",
        "vehicle",
    ] {
        let mut token = vec![0x60 | key.len() as u8];
        token.extend_from_slice(key.as_bytes());
        dict.push(token);
    }
    dict
}

fn arbitrary_image(u: &mut Unstructured<'_>, disparity: bool) -> arbitrary::Result<ImageData> {
    // Sizes mostly small, sometimes at the edges.
    let side = |u: &mut Unstructured<'_>| -> arbitrary::Result<u32> {
        Ok(match u.int_in_range(0..=9)? {
            0 => u.arbitrary()?,
            1 => 0,
            _ => u.int_in_range(1..=24)?,
        })
    };
    let (width, height) = (side(u)?, side(u)?);
    let exact = u.ratio(3, 4)?;
    let raw = |u: &mut Unstructured<'_>, bytes_per_pixel: usize| -> arbitrary::Result<Vec<u8>> {
        let n = if exact {
            (width as usize)
                .saturating_mul(height as usize)
                .saturating_mul(bytes_per_pixel)
                .min(4096)
        } else {
            u.int_in_range(0..=512)?
        };
        Ok(u.bytes(n.min(u.len()))?.to_vec())
    };
    Ok(match u.int_in_range(0..=4)? {
        0 if disparity => ImageData::Png {
            data: pixels::encode_disparity_png(
                width.clamp(1, 24) as usize,
                height.clamp(1, 24) as usize,
                &vec![3.5; (width.clamp(1, 24) * height.clamp(1, 24)) as usize],
            ),
        },
        0 => ImageData::Png {
            data: pixels::encode_rgb_png(1, 1, vec![1, 2, 3]),
        },
        1 => {
            let n: usize = u.int_in_range(0..=64)?;
            ImageData::Jpeg {
                data: u.bytes(n.min(u.len()))?.to_vec(),
            }
        }
        2 => ImageData::Rgb8 {
            width,
            height,
            data: raw(u, 3)?,
        },
        3 => ImageData::Gray8 {
            width,
            height,
            data: raw(u, 1)?,
        },
        _ => ImageData::DisparityF32Le {
            width,
            height,
            data: raw(u, 4)?,
        },
    })
}

fn arbitrary_frame(u: &mut Unstructured<'_>) -> arbitrary::Result<Frame> {
    let images = if u.arbitrary()? {
        FrameImages::Stereo {
            left: arbitrary_image(u, false)?,
            right: arbitrary_image(u, false)?,
        }
    } else {
        FrameImages::Disparity {
            image: arbitrary_image(u, false)?,
            disparity: arbitrary_image(u, true)?,
        }
    };
    let mut overrides = std::collections::BTreeMap::new();
    for _ in 0..u.int_in_range(0..=3)? {
        let name = if u.ratio(3, 4)? {
            (*u.choose(Params::NAMES)?).to_owned()
        } else {
            u.arbitrary::<String>()?
        };
        let value = match u.int_in_range(0..=3)? {
            0 => ParamValue::Bool(u.arbitrary()?),
            1 => ParamValue::Integer(u.arbitrary()?),
            2 => ParamValue::Float(u.arbitrary()?),
            _ => ParamValue::Text(u.arbitrary()?),
        };
        overrides.insert(name, value);
    }
    let mut camera = Camera::new(u.arbitrary()?, u.arbitrary()?);
    if u.arbitrary()? {
        camera.cx_px = Some(u.arbitrary()?);
        camera.cy_px = Some(u.arbitrary()?);
    }
    Ok(Frame {
        vehicle: if u.arbitrary()? {
            "ugv1".into()
        } else {
            u.arbitrary()?
        },
        seq: u.arbitrary()?,
        timestamp_ns: u.arbitrary()?,
        camera,
        images,
        overrides,
    })
}

/// `codec::frame_from_cbor`, the decoder of `POST /v1/frames` CBOR bodies and of Zenoh
/// frame payloads, then the admission's size check.
pub fn cbor_frame(large: bool) -> Target {
    Target {
        name: "cbor_frame",
        seeds: cbor_seeds(large),
        dict: cbor_dict(),
        generate: Some(|u| Ok(cbor(&arbitrary_frame(u)?))),
        repair: None,
        exec: Box::new(|bytes| match frame_from_cbor(bytes) {
            Ok(frame) => frame_label(&frame),
            Err(e) => {
                assert_eq!(e.code, ErrorCode::Undecodable, "{e:?}");
                api_label(&e)
            }
        }),
        alloc_cap: 256 * MIB,
        peak_budget: 64 * MIB,
        slow: Duration::from_secs(2),
        max_len: 4 * MIB,
    }
}

// ---------------------------------------------------------------------------------------
// Multipart bodies.

fn part(name: &str, filename: Option<&str>, content_type: Option<&str>, data: &[u8]) -> Vec<u8> {
    let mut out = format!("--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"{name}\"");
    if let Some(f) = filename {
        out += &format!("; filename=\"{f}\"");
    }
    out += "\r\n";
    if let Some(t) = content_type {
        out += &format!("Content-Type: {t}\r\n");
    }
    out += "\r\n";
    let mut out = out.into_bytes();
    out.extend_from_slice(data);
    out.extend_from_slice(b"\r\n");
    out
}

fn form(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut body = parts.concat();
    body.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
    body
}

const META: &str =
    r#"{"vehicle":"ugv1","seq":1,"camera":{"focal_px":721.5377,"baseline_m":0.5327}}"#;

fn multipart_seeds(large: bool) -> Vec<Vec<u8>> {
    let frame = png_frame("ugv1", 1, 32, 24);
    let FrameImages::Disparity {
        image: ImageData::Png { data: image },
        disparity: ImageData::Png { data: disparity },
    } = frame.images
    else {
        unreachable!("png_frame is an image + disparity frame of PNGs")
    };
    let jpeg = pixels::encode_rgb_jpeg(16, 16, &[120; 16 * 16 * 3], 85);
    let meta_full = r#"{"vehicle":"ugv-2","seq":18446744073709551615,"timestamp_ns":5,"camera":{"focal_px":500,"baseline_m":0.12,"cx_px":15.5,"cy_px":11.5},"overrides":{"memory":"last","svm_c":0.5,"labeling":"basic"}}"#;
    let mut seeds = vec![
        form(&[
            part("meta", None, None, META.as_bytes()),
            part("image", Some("i.png"), Some("image/png"), &image),
            part("disparity", Some("d.png"), Some("image/png"), &disparity),
        ]),
        form(&[
            part("meta", None, Some("application/json"), meta_full.as_bytes()),
            part("left", Some("l.jpg"), Some("image/jpeg"), &jpeg),
            part("right", Some("r.jpg"), Some("image/jpeg"), &jpeg),
        ]),
        form(&[
            part("left", Some("im3.png"), None, &fixture(TSUKUBA_LEFT)),
            part("right", Some("im4.png"), None, &fixture(TSUKUBA_RIGHT)),
            part("meta", None, None, META.as_bytes()),
        ]),
    ];
    if large {
        seeds.push(form(&[
            part("meta", None, None, META.as_bytes()),
            part("image", Some("k.png"), None, &fixture(KITTI_IMAGE)),
            part("disparity", Some("kd.png"), None, &fixture(KITTI_DISPARITY)),
        ]));
    }
    seeds
}

fn multipart_dict() -> Vec<Vec<u8>> {
    [
        &format!("\r\n--{BOUNDARY}\r\n")[..],
        &format!("--{BOUNDARY}--\r\n"),
        &format!("--{BOUNDARY}"),
        "Content-Disposition: form-data; name=\"meta\"\r\n\r\n",
        "Content-Disposition: form-data; name=\"image\"; filename=\"a.png\"\r\n",
        "Content-Type: image/png\r\n",
        "Content-Type: text/plain; charset=utf-8\r\n",
        "Content-Transfer-Encoding: base64\r\n",
        "name=\"left\"",
        "name=\"right\"",
        "name=\"disparity\"",
        "name=\"\"",
        "filename*=UTF-8''%e2%82%ac.png",
        "\r\n\r\n",
        "\"camera\":{\"focal_px\":1e308,\"baseline_m\":-0.0}",
        "\"overrides\":{\"memory\":\"true\",\"patch_size\":-1}",
        "\"seq\":-1",
        "\"vehicle\":\"../..\"",
        "{\"camera\":{\"focal_px\":NaN}}",
        "\u{89}PNG\r\n\u{1a}\n",
        "\u{ff}\u{d8}\u{ff}",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

fn arbitrary_form(u: &mut Unstructured<'_>) -> arbitrary::Result<Vec<u8>> {
    let png = pixels::encode_rgb_png(2, 2, vec![9; 12]);
    let disparity = pixels::encode_disparity_png(2, 2, &[1.5, 2.0, f32::NAN, 4.0]);
    let mut parts = Vec::new();
    for _ in 0..u.int_in_range(0..=5)? {
        let name = match u.int_in_range(0..=6)? {
            0 | 1 => "meta".to_owned(),
            2 => "left".into(),
            3 => "right".into(),
            4 => "image".into(),
            5 => "disparity".into(),
            _ => u.arbitrary()?,
        };
        let data = match (name.as_str(), u.int_in_range(0..=3)?) {
            ("meta", 0) => META.as_bytes().to_vec(),
            ("meta", 1) => {
                let mut overrides = serde_json::Map::new();
                overrides.insert(
                    (*u.choose(Params::NAMES)?).to_owned(),
                    u.arbitrary::<i32>()?.into(),
                );
                serde_json::to_vec(&serde_json::json!({
                    "vehicle": u.arbitrary::<String>()?,
                    "seq": u.arbitrary::<i64>()?,
                    "camera": {
                        "focal_px": u.arbitrary::<f32>()?,
                        "baseline_m": u.arbitrary::<f32>()?,
                    },
                    "overrides": overrides,
                }))
                .expect("JSON to memory")
            }
            ("disparity", 0 | 1) => disparity.clone(),
            (_, 0 | 1) => png.clone(),
            _ => u.arbitrary::<&[u8]>()?.to_vec(),
        };
        let filename = if u.arbitrary()? { Some("f.png") } else { None };
        parts.push(part(&name, filename, None, &data));
    }
    Ok(form(&parts))
}

fn multipart_request(body: Vec<u8>) -> axum::http::request::Parts {
    let (parts, ()) = Request::builder()
        .method("POST")
        .uri("/v1/frames")
        .header(
            header::CONTENT_TYPE,
            format!("multipart/form-data; boundary={BOUNDARY}"),
        )
        .header(header::CONTENT_LENGTH, body.len())
        .body(())
        .expect("a valid request")
        .into_parts();
    parts
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

/// `codec::frame_from_multipart` (the `multipart/form-data` path of `POST /v1/frames`),
/// then the admission's size check.
pub fn multipart(large: bool) -> Target {
    let rt = runtime();
    Target {
        name: "multipart",
        seeds: multipart_seeds(large),
        dict: multipart_dict(),
        generate: Some(arbitrary_form),
        repair: None,
        exec: Box::new(move |bytes| {
            let parts = multipart_request(bytes.to_vec());
            let body = Bytes::copy_from_slice(bytes);
            match rt.block_on(frame_from_multipart(parts, body)) {
                Ok(frame) => frame_label(&frame),
                Err(e) => {
                    assert!(
                        matches!(e.code, ErrorCode::Undecodable | ErrorCode::Unprocessable),
                        "{e:?}"
                    );
                    api_label(&e)
                }
            }
        }),
        alloc_cap: 256 * MIB,
        peak_budget: 64 * MIB,
        slow: Duration::from_secs(2),
        max_len: 4 * MIB,
    }
}

// ---------------------------------------------------------------------------------------
// The router.

/// A processor that answers a 1x1 all-ground result at once (the pipeline is not what
/// this target fuzzes, and is far slower than the decoding in front of it).
fn echo_factory() -> ProcessorFactory {
    Arc::new(|| -> Processor {
        Box::new(
            |frame: &Frame,
             _: &Params,
             _: &farsight_core::model_bank::ModelBank,
             _: &dyn Fn() -> bool| { Ok(all_ground_result(frame)) },
        )
    })
}

/// `POST /v1/frames` through the real router, in process (`tower::ServiceExt::oneshot`,
/// no socket), with the default limits and an echo processor. Asserts no 500 and that
/// every refusal is the JSON error body with its code.
pub fn http_router() -> Target {
    let rt = runtime();
    let state = ServiceState::new(test_config(1), echo_factory()).expect("a service state");
    let app = farsight_server::service::http::app(state);
    let mut seeds: Vec<Vec<u8>> = Vec::new();
    for body in multipart_seeds(false).into_iter().take(2) {
        seeds.push([&[1u8][..], &body].concat());
    }
    seeds.push([&[3u8][..], &multipart_seeds(false)[0]].concat());
    for body in cbor_seeds(false).into_iter().take(3) {
        seeds.push([&[0u8][..], &body].concat());
    }
    let mut dict = multipart_dict();
    dict.extend(cbor_dict());
    Target {
        name: "http_router",
        seeds,
        dict,
        generate: Some(|u| {
            let kind: u8 = u.arbitrary()?;
            let body = if kind & 1 == 1 {
                arbitrary_form(u)?
            } else {
                cbor(&arbitrary_frame(u)?)
            };
            Ok([&[kind][..], &body].concat())
        }),
        repair: None,
        exec: Box::new(move |bytes| {
            let Some((&kind, body)) = bytes.split_first() else {
                return "empty input".into();
            };
            let content_type = if kind & 1 == 1 {
                format!("multipart/form-data; boundary={BOUNDARY}")
            } else {
                "application/cbor".to_owned()
            };
            let mut request = Request::builder()
                .method("POST")
                .uri("/v1/frames")
                .header(header::CONTENT_TYPE, content_type)
                .header(header::CONTENT_LENGTH, body.len());
            if kind & 2 == 2 {
                request = request.header(header::ACCEPT, "application/cbor");
            }
            let request = request
                .body(Body::from(body.to_vec()))
                .expect("a valid request");
            let app = app.clone();
            rt.block_on(async move {
                let response = app
                    .oneshot(request)
                    .await
                    .expect("the router is infallible");
                let status = response.status();
                let bytes = axum::body::to_bytes(response.into_body(), 64 * MIB)
                    .await
                    .expect("the answer is readable");
                assert_ne!(
                    status,
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "{}",
                    String::from_utf8_lossy(&bytes)
                );
                if status == StatusCode::OK {
                    return format!("ok:{}", if kind & 2 == 2 { "cbor" } else { "json" });
                }
                let json: serde_json::Value = serde_json::from_slice(&bytes)
                    .unwrap_or_else(|e| panic!("a {status} whose body is not JSON: {e}"));
                let code = json["error"]["code"]
                    .as_str()
                    .unwrap_or_else(|| panic!("a {status} without an error code: {json}"));
                let message = json["error"]["message"].as_str().unwrap_or_default();
                label(&format!("http {}:{code}", status.as_u16()), message)
            })
        }),
        alloc_cap: 256 * MIB,
        peak_budget: 96 * MIB,
        slow: Duration::from_secs(2),
        max_len: 4 * MIB,
    }
}

// ---------------------------------------------------------------------------------------
// Image decoders.

/// Recomputes every chunk's CRC of a PNG (after the signature), so that a mutated chunk
/// reaches the decoder instead of failing its checksum.
pub fn repair_png(bytes: &mut [u8]) {
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return;
    }
    let mut at = 8;
    while at + 12 <= bytes.len() {
        let len = u32::from_be_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= bytes.len()) else {
            break;
        };
        let mut crc = flate2::Crc::new();
        crc.update(&bytes[at + 4..end]);
        bytes[end..end + 4].copy_from_slice(&crc.sum().to_be_bytes());
        at = end + 4;
    }
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let mut crc = flate2::Crc::new();
    crc.update(kind);
    crc.update(data);
    out.extend_from_slice(&crc.sum().to_be_bytes());
}

/// A structurally valid PNG (chunks, checksums, zlib) of arbitrary header and pixel data.
fn arbitrary_png(u: &mut Unstructured<'_>) -> arbitrary::Result<Vec<u8>> {
    use std::io::Write as _;
    // (colour type, bit depth) pairs the format allows.
    const KINDS: [(u8, u8); 15] = [
        (0, 1),
        (0, 2),
        (0, 4),
        (0, 8),
        (0, 16),
        (2, 8),
        (2, 16),
        (3, 1),
        (3, 8),
        (4, 8),
        (4, 16),
        (6, 8),
        (6, 16),
        (2, 4),
        (7, 8),
    ];
    let side = |u: &mut Unstructured<'_>| -> arbitrary::Result<u32> {
        Ok(match u.int_in_range(0..=7)? {
            0 => u.arbitrary()?,
            1 => u.int_in_range(1000..=70000)?,
            _ => u.int_in_range(0..=40)?,
        })
    };
    let (width, height) = (side(u)?, side(u)?);
    let (colour, depth) = *u.choose(&KINDS)?;
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[depth, colour, 0, 0, u.int_in_range(0..=1)?]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    png_chunk(&mut out, b"IHDR", &ihdr);
    if colour == 3 || u.ratio(1, 8)? {
        let n = u.int_in_range(0..=8)? * 3;
        png_chunk(&mut out, b"PLTE", u.bytes(n.min(u.len()))?);
    }
    if u.ratio(1, 8)? {
        let n = u.int_in_range(0..=6)?;
        png_chunk(&mut out, b"tRNS", u.bytes(n.min(u.len()))?);
    }
    // Scanlines: a filter byte then the row, for a share of the rows or all of them.
    let channels = match colour {
        2 => 3,
        4 => 2,
        6 => 4,
        _ => 1,
    };
    let row = (width as usize * channels * depth as usize).div_ceil(8) + 1;
    let rows = (height as usize).min(64);
    let want = (row.min(512) * rows).min(32 * 1024);
    let mut raw: Vec<u8> = u.bytes(want.min(u.len()))?.to_vec();
    if u.ratio(1, 2)? {
        raw.resize(want, 0);
    }
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(&raw).expect("compressing to memory");
    let idat = z.finish().expect("compressing to memory");
    let split = if u.arbitrary()? {
        idat.len() / 2
    } else {
        idat.len()
    };
    png_chunk(&mut out, b"IDAT", &idat[..split]);
    if split < idat.len() {
        png_chunk(&mut out, b"IDAT", &idat[split..]);
    }
    if u.ratio(7, 8)? {
        png_chunk(&mut out, b"IEND", &[]);
    }
    Ok(out)
}

/// `ok <what>`, or `err <what> <kind>` (with the decoder's message for undecodable files
/// when `detail`).
fn pixel_label<T>(what: &str, result: &Result<T, pixels::PixelError>, detail: bool) -> String {
    match result {
        Ok(_) => format!("ok {what}"),
        Err(e) => {
            let kind = match e {
                pixels::PixelError::Undecodable { .. } => "undecodable",
                pixels::PixelError::TooLarge { .. } => "too large",
                pixels::PixelError::BadLength { .. } => "bad length",
                pixels::PixelError::NotADisparity(_) => "not a disparity",
                pixels::PixelError::Empty => "empty",
            };
            // The decoder's own message only for undecodable files (it names the check).
            if detail && matches!(e, pixels::PixelError::Undecodable { .. }) {
                label(&format!("err {what} {kind}"), &e.to_string())
            } else {
                format!("err {what} {kind}")
            }
        }
    }
}

fn check_rgb(result: &Result<pixels::Pixels, pixels::PixelError>) {
    if let Ok(p) = result {
        assert_eq!(
            p.data.len(),
            p.width * p.height * p.channels,
            "RGB buffer size"
        );
        assert!((p.width * p.height) as u64 <= MAX_PIXELS && p.width * p.height > 0);
    }
}

fn check_disparity(result: &Result<pixels::DisparityMap, pixels::PixelError>) {
    if let Ok(d) = result {
        assert_eq!(d.data.len(), d.width * d.height, "disparity buffer size");
        assert!((d.width * d.height) as u64 <= MAX_PIXELS && d.width * d.height > 0);
        assert!(
            d.data.iter().all(|v| v.is_nan() || *v > 0.0),
            "invalid disparity kept"
        );
    }
}

fn raw_image(bytes: &[u8]) -> Option<(u8, ImageData)> {
    if bytes.len() < 9 {
        return None;
    }
    let kind = bytes[0] % 3;
    let width = u32::from_le_bytes(bytes[1..5].try_into().expect("4 bytes"));
    let height = u32::from_le_bytes(bytes[5..9].try_into().expect("4 bytes"));
    let data = bytes[9..].to_vec();
    Some((
        kind,
        match kind {
            0 => ImageData::Rgb8 {
                width,
                height,
                data,
            },
            1 => ImageData::Gray8 {
                width,
                height,
                data,
            },
            _ => ImageData::DisparityF32Le {
                width,
                height,
                data,
            },
        },
    ))
}

fn raw_seed(kind: u8, width: u32, height: u32, data: &[u8]) -> Vec<u8> {
    let mut out = vec![kind];
    out.extend_from_slice(&width.to_le_bytes());
    out.extend_from_slice(&height.to_le_bytes());
    out.extend_from_slice(data);
    out
}

/// `pixels::decode_rgb` / `decode_disparity` / `decode_labels` with a pixel bound of
/// [`MAX_PIXELS`]: the decoders every frame's images go through.
pub fn pixels_target(large: bool) -> Target {
    let mut seeds = vec![
        fixture(TSUKUBA_LEFT),
        fixture(VENUS_LEFT),
        fixture(KITTI_DISPARITY),
        pixels::encode_rgb_png(8, 6, (0..144).map(|i| i as u8).collect()),
        pixels::encode_grey_png(5, 3, (0..15).collect()),
        pixels::encode_disparity_png(7, 5, &[2.5; 35]),
        pixels::encode_mask_png(4, 4, &[0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0]),
        pixels::encode_rgb_jpeg(24, 16, &[77; 24 * 16 * 3], 90),
        raw_seed(0, 2, 2, &[1; 12]),
        raw_seed(1, 3, 1, &[1, 2, 3]),
        raw_seed(2, 2, 1, &[0, 0, 0x80, 0x3f, 0, 0, 0xc0, 0x7f]),
    ];
    if large {
        seeds.push(fixture(KITTI_IMAGE));
    }
    let dict = [
        &b"\x89PNG\r\n\x1a\n"[..],
        b"IHDR",
        b"IDAT",
        b"IEND",
        b"PLTE",
        b"tRNS",
        b"\x00\x00\x00\x0dIHDR",
        b"\xff\xd8\xff\xe0",
        b"\xff\xd9",
        b"\xff\xda",
        b"\xff\xc0\x00\x11\x08\xff\xff\xff\xff\x03",
        b"\xff\xc4",
        b"\xff\xdb",
        b"\xff\xdd\x00\x04\x00\x00",
    ]
    .iter()
    .map(|t| t.to_vec())
    .collect();
    Target {
        name: "pixels",
        seeds,
        dict,
        generate: Some(|u| {
            Ok(match u.int_in_range(0..=5)? {
                0 => {
                    let kind = u.arbitrary()?;
                    let side = |u: &mut Unstructured<'_>| -> arbitrary::Result<u32> {
                        Ok(if u.arbitrary()? {
                            u.arbitrary()?
                        } else {
                            u.int_in_range(0..=8)?
                        })
                    };
                    let (w, h) = (side(u)?, side(u)?);
                    raw_seed(kind, w, h, u.arbitrary()?)
                }
                _ => arbitrary_png(u)?,
            })
        }),
        repair: Some(repair_png),
        exec: Box::new(|bytes| {
            if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
                let image = ImageData::Png {
                    data: bytes.to_vec(),
                };
                let rgb = pixels::decode_rgb(&image, MAX_PIXELS);
                check_rgb(&rgb);
                let disparity = pixels::decode_disparity(&image, MAX_PIXELS);
                check_disparity(&disparity);
                let labels = pixels::decode_labels(bytes, MAX_PIXELS);
                if let Ok(l) = &labels {
                    assert_eq!(l.data.len(), l.width * l.height * l.channels);
                }
                // Led by the colour decode's outcome; the other two by kind only.
                format!(
                    "{} (png; {}; {})",
                    pixel_label("rgb", &rgb, true),
                    pixel_label("disparity", &disparity, false),
                    pixel_label("labels", &labels, false)
                )
            } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
                let image = ImageData::Jpeg {
                    data: bytes.to_vec(),
                };
                let rgb = pixels::decode_rgb(&image, MAX_PIXELS);
                check_rgb(&rgb);
                let disparity = pixels::decode_disparity(&image, MAX_PIXELS);
                assert!(matches!(
                    disparity,
                    Err(pixels::PixelError::NotADisparity(_))
                ));
                format!("{} (jpeg)", pixel_label("rgb", &rgb, true))
            } else if let Some((kind, image)) = raw_image(bytes) {
                if kind == 2 {
                    let d = pixels::decode_disparity(&image, MAX_PIXELS);
                    check_disparity(&d);
                    format!("{} (raw f32)", pixel_label("disparity", &d, true))
                } else {
                    let rgb = pixels::decode_rgb(&image, MAX_PIXELS);
                    check_rgb(&rgb);
                    format!(
                        "{} (raw {})",
                        pixel_label("rgb", &rgb, true),
                        image.format_name()
                    )
                }
            } else {
                "err too short".into()
            }
        }),
        alloc_cap: 256 * MIB,
        // 1 MiP at up to 8 bytes a pixel (RGBA16) while decoding, its RGB and f32 copies,
        // and the input itself, twice.
        peak_budget: 8 * MAX_PIXELS as usize * 3 + 8 * MIB,
        slow: Duration::from_secs(2),
        max_len: 4 * MIB,
    }
}

// ---------------------------------------------------------------------------------------
// The LAGR MAT-file reader.

const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// A MAT-file element: tag and data padded to 8 bytes.
fn mat_element(out: &mut Vec<u8>, big: bool, kind: u32, data: &[u8]) {
    let word = |v: u32| {
        if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    out.extend_from_slice(&word(kind));
    out.extend_from_slice(&word(data.len() as u32));
    out.extend_from_slice(data);
    out.resize(out.len().div_ceil(8) * 8, 0);
}

/// One array of a MAT-file being built.
struct MatSpec<'a> {
    class: u32,
    dims: &'a [i32],
    name: &'a str,
    storage: u32,
    data: Vec<u8>,
    compressed: bool,
}

fn mat_file(big: bool, arrays: &[MatSpec<'_>]) -> Vec<u8> {
    use std::io::Write as _;
    let mut out = vec![b' '; 116];
    out[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(if big { &[0x01, 0x00] } else { &[0x00, 0x01] });
    out.extend_from_slice(if big { b"MI" } else { b"IM" });
    for a in arrays {
        let word = |v: u32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let mut m = Vec::new();
        let mut flags = word(a.class).to_vec();
        flags.extend_from_slice(&[0; 4]);
        mat_element(&mut m, big, MI_UINT32, &flags);
        let dims: Vec<u8> = a.dims.iter().flat_map(|&d| word(d as u32)).collect();
        mat_element(&mut m, big, MI_INT32, &dims);
        mat_element(&mut m, big, MI_INT8, a.name.as_bytes());
        mat_element(&mut m, big, a.storage, &a.data);
        let mut matrix = Vec::new();
        mat_element(&mut matrix, big, MI_MATRIX, &m);
        if a.compressed {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            z.write_all(&matrix).expect("compressing to memory");
            let z = z.finish().expect("compressing to memory");
            // A compressed element is not padded.
            out.extend_from_slice(&word(MI_COMPRESSED));
            out.extend_from_slice(&word(z.len() as u32));
            out.extend_from_slice(&z);
        } else {
            out.extend_from_slice(&matrix);
        }
    }
    out
}

const LAGR_NAMES: [&str; 4] = [
    "im_rgb",
    "im_disparity",
    "stereo_disparity_valid",
    "manual_human_labeling_mask",
];

fn small_lagr(big: bool, compressed: bool) -> Vec<u8> {
    let (w, h) = (4i32, 3i32);
    let n = (w * h) as usize;
    let f32s = |v: f32| -> Vec<u8> {
        (0..n)
            .flat_map(|i| {
                let x = v + i as f32;
                if big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    };
    mat_file(
        big,
        &[
            MatSpec {
                class: 9,
                dims: &[w, h, 3],
                name: LAGR_NAMES[0],
                storage: 2,
                data: (0..3 * n).map(|i| i as u8).collect(),
                compressed,
            },
            MatSpec {
                class: 7,
                dims: &[w, h],
                name: LAGR_NAMES[1],
                storage: 7,
                data: f32s(1.0),
                compressed,
            },
            MatSpec {
                class: 9,
                dims: &[w, h],
                name: LAGR_NAMES[2],
                storage: 2,
                data: vec![1; n],
                compressed: false,
            },
            MatSpec {
                class: 6,
                dims: &[w, h, 1],
                name: LAGR_NAMES[3],
                storage: 2,
                data: (0..n).map(|i| (i % 3) as u8).collect(),
                compressed,
            },
        ],
    )
}

/// A MAT-file of arbitrary arrays: names mostly the LAGR ones, dims small (zero
/// included), classes and storage types any code, data of the declared size or not.
fn arbitrary_mat(u: &mut Unstructured<'_>) -> arbitrary::Result<Vec<u8>> {
    let big = u.ratio(1, 4)?;
    let mut names = Vec::new();
    let mut dims = Vec::new();
    let mut specs = Vec::new();
    let (w, h) = (u.int_in_range(0..=5)?, u.int_in_range(0..=5)?);
    for i in 0..u.int_in_range(0..=5)? {
        names.push(if u.ratio(4, 5)? {
            LAGR_NAMES[i % 4].to_owned()
        } else {
            u.arbitrary::<String>()?
        });
        let d: Vec<i32> = match u.int_in_range(0..=5)? {
            0 => (0..u.int_in_range(0..=4)?)
                .map(|_| u.int_in_range(-1..=6))
                .collect::<arbitrary::Result<_>>()?,
            1 | 2 if i == 0 => vec![w, h, 3],
            _ => vec![w, h],
        };
        dims.push(d);
    }
    for d in &dims {
        let count: usize = d.iter().map(|&d| d.max(0) as usize).product();
        let storage = *u.choose(&[1u32, 2, 3, 4, 5, 6, 7, 9, 12, 13, 16, 17, 18, 8, 0])?;
        let size = match storage {
            3 | 4 | 17 => 2,
            5..=7 | 18 => 4,
            9 | 12 | 13 => 8,
            _ => 1,
        };
        let n = if u.ratio(4, 5)? {
            (count * size).min(4096)
        } else {
            u.int_in_range(0..=64)?
        };
        let mut data = u.bytes(n.min(u.len()))?.to_vec();
        data.resize(n, 1);
        specs.push((
            *u.choose(&[9u32, 6, 7, 8, 10, 11, 12, 13, 14, 15, 4, 1, 2, 3, 5, 0, 255])?,
            storage,
            data,
            u.ratio(1, 3)?,
        ));
    }
    let arrays: Vec<MatSpec<'_>> = specs
        .into_iter()
        .enumerate()
        .map(|(i, (class, storage, data, compressed))| MatSpec {
            class,
            dims: &dims[i],
            name: &names[i],
            storage,
            data,
            compressed,
        })
        .collect();
    Ok(mat_file(big, &arrays))
}

/// `mat::read_arrays` (typed `MatError`) and `lagr::parse_lagr` over one MAT-file, as
/// `farsight-replay lagr:...` reads every frame.
pub fn lagr_mat(large: bool) -> Target {
    let mut seeds = vec![
        small_lagr(false, false),
        small_lagr(false, true),
        small_lagr(true, false),
        small_lagr(true, true),
        fixture(LAGR_1),
    ];
    if large {
        seeds.push(fixture(LAGR_2));
    }
    let mut dict: Vec<Vec<u8>> = [MI_MATRIX, MI_COMPRESSED, MI_INT32, MI_UINT32, 0xffff_fff8]
        .iter()
        .flat_map(|k| [k.to_le_bytes().to_vec(), k.to_be_bytes().to_vec()])
        .collect();
    dict.extend([b"IM".to_vec(), b"MI".to_vec(), b"\x78\x9c".to_vec()]);
    dict.extend(LAGR_NAMES.iter().map(|n| n.as_bytes().to_vec()));
    Target {
        name: "lagr_mat",
        seeds,
        dict,
        generate: Some(arbitrary_mat),
        repair: None,
        exec: Box::new(|bytes| {
            let wanted = |name: &str| LAGR_NAMES.contains(&name);
            let arrays = match mat::read_arrays(bytes, &wanted) {
                Ok(arrays) => arrays,
                Err(e) => {
                    let kind = match &e {
                        mat::MatError::NotMat(_) => "not mat",
                        mat::MatError::Truncated { .. } => "truncated",
                        mat::MatError::Inflate { .. } => "inflate",
                        mat::MatError::BadArray { .. } => "bad array",
                    };
                    return label(&format!("mat err:{kind}"), &e.to_string());
                }
            };
            for a in &arrays {
                let count: usize = a.dims.iter().product();
                assert_eq!(a.values.len(), count, "values of `{}` vs its dims", a.name);
            }
            match lagr::parse_lagr(bytes) {
                Ok(frame) => {
                    let n = frame.width * frame.height;
                    assert_eq!(frame.rgb.len(), 3 * n);
                    assert_eq!(frame.disparity.len(), n);
                    assert!(frame.labels.as_ref().is_none_or(|l| l.len() == n));
                    format!("ok lagr (labels: {})", frame.labels.is_some())
                }
                Err(e) => label("lagr err", &e),
            }
        }),
        alloc_cap: 512 * MIB,
        // The 7 MB fixture's arrays in their storage type and as f64, the frame, and the
        // input: about 60 MiB.
        peak_budget: 192 * MIB,
        slow: Duration::from_secs(3),
        max_len: 8 * MIB,
    }
}
