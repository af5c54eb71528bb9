//! Request bodies in, results out: multipart forms and CBOR into [`Frame`]s, a
//! [`FrameResult`] out as JSON (mask as a base64 PNG) or CBOR.
//!
//! **Multipart** (`curl -F`): a `meta` part with JSON
//! `{"vehicle", "seq", "timestamp_ns", "camera": {"focal_px", "baseline_m", "cx_px", "cy_px"},
//! "overrides"}` (the principal point `cx_px`, `cy_px` optional: the image centre)
//! (`vehicle` defaults to `http`, `seq` and `timestamp_ns` to 0, `overrides` to none),
//! and either `left` + `right` (a stereo pair) or `image` + `disparity` (a 16-bit PNG,
//! value = disparity x 256, 0 = invalid). Images are PNG or JPEG, told apart by their
//! first bytes.
//!
//! **CBOR**: a `farsight_proto::Frame`, images encoded or raw.
//!
//! **JSON result**: the `FrameResult` fields, with `mask` replaced by `mask_png_base64`,
//! the standard base64 of an 8-bit grey PNG holding the label codes (0, 1, 2); the cost
//! grid's cells are a JSON array of integers (serde's human-readable form of
//! `farsight_proto::Costmap`).

use std::collections::BTreeMap;
use std::io::Cursor;

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request};
use base64::Engine as _;
use farsight_proto::{
    Camera, Costmap, Frame, FrameImages, FrameResult, ImageData, ParamValue, pixels,
};
use serde::Deserialize;

use super::error::{ApiError, ErrorCode};

/// The `meta` part of a multipart frame.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameMeta {
    #[serde(default = "default_vehicle")]
    vehicle: String,
    #[serde(default)]
    seq: u64,
    #[serde(default)]
    timestamp_ns: u64,
    camera: Camera,
    #[serde(default)]
    overrides: BTreeMap<String, ParamValue>,
}

fn default_vehicle() -> String {
    "http".into()
}

/// The multipart parts that carry images.
const IMAGE_PARTS: [&str; 4] = ["left", "right", "image", "disparity"];

fn undecodable(message: impl Into<String>) -> ApiError {
    ApiError::new(ErrorCode::Undecodable, message)
}

fn unprocessable(message: impl Into<String>) -> ApiError {
    ApiError::new(ErrorCode::Unprocessable, message)
}

/// An image file's bytes as [`ImageData`], by its signature.
fn image_file(part: &str, data: Vec<u8>) -> Result<ImageData, ApiError> {
    if data.starts_with(b"\x89PNG\r\n\x1a\n") {
        Ok(ImageData::Png { data })
    } else if data.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Ok(ImageData::Jpeg { data })
    } else {
        Err(undecodable(format!(
            "part `{part}` is neither PNG nor JPEG"
        )))
    }
}

/// Parses a `multipart/form-data` request (already read into `body`).
pub async fn frame_from_multipart(
    parts: axum::http::request::Parts,
    body: Bytes,
) -> Result<Frame, ApiError> {
    let request = Request::from_parts(parts, axum::body::Body::from(body));
    let mut form = Multipart::from_request(request, &())
        .await
        .map_err(|e| undecodable(format!("multipart body: {e}")))?;
    let mut meta = None;
    let mut images: BTreeMap<&'static str, ImageData> = BTreeMap::new();
    while let Some(field) = form
        .next_field()
        .await
        .map_err(|e| undecodable(format!("multipart body: {e}")))?
    {
        let name = field.name().unwrap_or_default().to_owned();
        let data = field
            .bytes()
            .await
            .map_err(|e| undecodable(format!("multipart part `{name}`: {e}")))?;
        if name == "meta" {
            let parsed: FrameMeta = serde_json::from_slice(&data)
                .map_err(|e| undecodable(format!("part `meta` is not valid frame JSON: {e}")))?;
            meta = Some(parsed);
        } else if let Some(part) = IMAGE_PARTS.iter().find(|p| **p == name) {
            images.insert(part, image_file(part, data.to_vec())?);
        } else {
            return Err(unprocessable(format!(
                "unknown part `{name}` (expected meta, left + right, or image + disparity)"
            )));
        }
    }
    let meta = meta.ok_or_else(|| unprocessable("missing part `meta`"))?;
    let mut take = |name| images.remove(name);
    let images = match (
        take("left"),
        take("right"),
        take("image"),
        take("disparity"),
    ) {
        (Some(left), Some(right), None, None) => FrameImages::Stereo { left, right },
        (None, None, Some(image), Some(disparity)) => FrameImages::Disparity { image, disparity },
        _ => {
            return Err(unprocessable(
                "expected parts `left` + `right` or `image` + `disparity`, and not both",
            ));
        }
    };
    Ok(Frame {
        vehicle: meta.vehicle,
        seq: meta.seq,
        timestamp_ns: meta.timestamp_ns,
        camera: meta.camera,
        images,
        overrides: meta.overrides,
    })
}

/// Refuses a Zenoh payload of `len` bytes over `max_bytes` (413, as over HTTP), before it
/// is decoded.
pub fn check_payload(len: usize, max_bytes: usize) -> Result<(), ApiError> {
    if len > max_bytes {
        return Err(ApiError::new(
            ErrorCode::PayloadTooLarge,
            format!("payload of {len} bytes over the limit of {max_bytes} bytes"),
        ));
    }
    Ok(())
}

/// Parses a CBOR `Frame` from a byte slice or any reader (a Zenoh payload is read in
/// place: a large one arrives in fragments, which a slice would first copy together).
/// The frame must be the whole body: trailing bytes are refused.
pub fn frame_from_cbor(mut body: impl std::io::Read) -> Result<Frame, ApiError> {
    let frame = ciborium::from_reader(&mut body)
        .map_err(|e| undecodable(format!("CBOR frame: {}", cbor_error(e))))?;
    match body.read(&mut [0u8; 1]) {
        Ok(0) => Ok(frame),
        Ok(_) => Err(undecodable("CBOR frame: trailing bytes after the frame")),
        Err(e) => Err(undecodable(format!("CBOR frame: reading failed: {e}"))),
    }
}

/// A CBOR decoding error as a sentence (ciborium's `Display` is its `Debug` form).
fn cbor_error(e: ciborium::de::Error<std::io::Error>) -> String {
    use ciborium::de::Error;
    match e {
        Error::Io(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            "the body ends before the frame does".into()
        }
        Error::Io(e) => format!("reading failed: {e}"),
        Error::Syntax(offset) => format!("not valid CBOR at byte {offset}"),
        Error::Semantic(Some(offset), message) => format!("{message} (at byte {offset})"),
        Error::Semantic(None, message) => message,
        Error::RecursionLimitExceeded => "nested too deeply".into(),
    }
}

fn image_pixels(part: &str, image: &ImageData) -> Result<u64, ApiError> {
    let file = |data: &[u8], format| {
        image::ImageReader::with_format(Cursor::new(data), format)
            .into_dimensions()
            .map(|(w, h)| w as u64 * h as u64)
            .map_err(|e| {
                undecodable(format!(
                    "image part `{part}`: {}",
                    pixels::decoder_message(&e)
                ))
            })
    };
    match image {
        ImageData::Png { data } => file(data, image::ImageFormat::Png),
        ImageData::Jpeg { data } => file(data, image::ImageFormat::Jpeg),
        ImageData::Rgb8 { width, height, .. }
        | ImageData::Gray8 { width, height, .. }
        | ImageData::DisparityF32Le { width, height, .. } => Ok(*width as u64 * *height as u64),
    }
}

/// Refuses (413) a frame whose images are over `max_pixels`, reading only the file headers,
/// before it takes a place in the queue.
pub fn check_pixels(frame: &Frame, max_pixels: u64) -> Result<(), ApiError> {
    let parts = match &frame.images {
        FrameImages::Stereo { left, right } => [("left", left), ("right", right)],
        FrameImages::Disparity { image, disparity } => [("image", image), ("disparity", disparity)],
    };
    for (part, image) in parts {
        let n = image_pixels(part, image)?;
        if n > max_pixels {
            return Err(ApiError::new(
                ErrorCode::PayloadTooLarge,
                format!("image part `{part}` has {n} pixels, over the limit of {max_pixels}"),
            ));
        }
    }
    Ok(())
}

/// The result as JSON: `mask` replaced by `mask_png_base64`.
pub fn result_to_json(result: &FrameResult) -> serde_json::Value {
    let png = pixels::encode_mask_png(result.width as usize, result.height as usize, &result.mask);
    let mut value = serde_json::to_value(result).expect("a FrameResult serialises to JSON");
    if let Some(object) = value.as_object_mut() {
        object.remove("mask");
        object.insert(
            "mask_png_base64".into(),
            base64::engine::general_purpose::STANDARD.encode(png).into(),
        );
    }
    value
}

/// The result as CBOR, as is.
pub fn result_to_cbor(result: &FrameResult) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(result, &mut out).expect("CBOR encoding to memory cannot fail");
    out
}

/// A cost grid as CBOR (its cells a byte string of int8).
pub fn costmap_to_cbor(costmap: &Costmap) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(costmap, &mut out).expect("CBOR encoding to memory cannot fail");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::workers::tests::{echo, tiny_frame};

    #[test]
    fn json_result_carries_the_mask_as_base64_png() {
        let mut result = echo(&tiny_frame("v", 1));
        result.width = 2;
        result.mask = vec![0, 1];
        let json = result_to_json(&result);
        assert!(json.get("mask").is_none());
        let png = base64::engine::general_purpose::STANDARD
            .decode(json["mask_png_base64"].as_str().unwrap())
            .unwrap();
        let labels = pixels::decode_labels(&png, 100).unwrap();
        assert_eq!(labels.data, [0, 1]);
    }

    #[test]
    fn pixel_limit_reads_headers_only() {
        let png = pixels::encode_grey_png(10, 10, vec![0; 100]);
        let mut frame = tiny_frame("v", 1);
        frame.images = FrameImages::Disparity {
            image: ImageData::Png { data: png },
            disparity: pixels::disparity_f32_le(10, 10, &[1.0; 100]),
        };
        assert!(check_pixels(&frame, 100).is_ok());
        assert_eq!(
            check_pixels(&frame, 99).unwrap_err().code,
            ErrorCode::PayloadTooLarge
        );
        frame.images = FrameImages::Disparity {
            image: ImageData::Png {
                data: b"\x89PNG\r\n\x1a\nbroken".to_vec(),
            },
            disparity: pixels::disparity_f32_le(1, 1, &[1.0]),
        };
        assert_eq!(
            check_pixels(&frame, 100).unwrap_err().code,
            ErrorCode::Undecodable
        );
    }

    #[test]
    fn cbor_garbage_is_undecodable() {
        assert_eq!(
            frame_from_cbor(&b"\xff\x00"[..]).unwrap_err().code,
            ErrorCode::Undecodable
        );
    }

    #[test]
    fn cbor_errors_are_sentences_and_trailing_bytes_are_refused() {
        let mut bytes = Vec::new();
        ciborium::into_writer(&tiny_frame("v", 1), &mut bytes).unwrap();
        assert!(frame_from_cbor(&bytes[..]).is_ok());
        let truncated = frame_from_cbor(&bytes[..bytes.len() / 2]).unwrap_err();
        assert_eq!(truncated.code, ErrorCode::Undecodable);
        assert!(
            truncated.message.contains("ends before") && !truncated.message.contains("Io("),
            "{}",
            truncated.message
        );
        bytes.push(0);
        let trailing = frame_from_cbor(&bytes[..]).unwrap_err();
        assert!(
            trailing.message.contains("trailing"),
            "{}",
            trailing.message
        );
    }
}
