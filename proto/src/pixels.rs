//! Decoding [`ImageData`] into plain pixel buffers, and encoding masks and disparity maps
//! as PNG. Pure functions over bytes: no files, no network.

use std::io::Cursor;

use image::{ImageDecoder, ImageFormat, ImageReader, Limits};

use crate::frame::ImageData;
use crate::labels::{GROUND, OBSTACLE, UNKNOWN};

/// Scale of the 16-bit disparity PNG convention: value = disparity x 256.
pub const DISPARITY_PNG_SCALE: f32 = 256.0;

/// Default cap on decoded pixels per image (4096 x 4096).
pub const DEFAULT_MAX_PIXELS: u64 = 4096 * 4096;

/// A decoded image: row-major, top row first, `channels` bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Pixels {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Bytes per pixel: 3 for RGB, 1 for grey.
    pub channels: usize,
    /// `width * height * channels` bytes.
    pub data: Vec<u8>,
}

/// A decoded disparity map: row-major, NaN where invalid.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` disparities in pixels.
    pub data: Vec<f32>,
}

/// An image that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PixelError {
    /// The bytes are not a decodable image of the declared format.
    #[error("undecodable {format}: {reason}")]
    Undecodable {
        /// Declared format.
        format: &'static str,
        /// Decoder message.
        reason: String,
    },
    /// More pixels than allowed.
    #[error("image of {width}x{height} exceeds the limit of {limit} pixels")]
    TooLarge {
        /// Width.
        width: u64,
        /// Height.
        height: u64,
        /// The pixel limit.
        limit: u64,
    },
    /// A raw buffer whose length does not match its size.
    #[error("raw {format} buffer of {len} bytes does not match {width}x{height}")]
    BadLength {
        /// Declared format.
        format: &'static str,
        /// Bytes given.
        len: usize,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
    },
    /// A disparity map given in a format that cannot carry one.
    #[error("disparity must be a 16-bit grey PNG or raw f32, not {0}")]
    NotADisparity(&'static str),
    /// An empty image.
    #[error("image has no pixels")]
    Empty,
}

impl ImageData {
    /// Short name of the format, as used in errors.
    pub fn format_name(&self) -> &'static str {
        match self {
            ImageData::Png { .. } => "png",
            ImageData::Jpeg { .. } => "jpeg",
            ImageData::Rgb8 { .. } => "rgb8",
            ImageData::Gray8 { .. } => "gray8",
            ImageData::DisparityF32Le { .. } => "disparity_f32_le",
        }
    }
}

fn check_size(width: u64, height: u64, max_pixels: u64) -> Result<(), PixelError> {
    if width == 0 || height == 0 {
        return Err(PixelError::Empty);
    }
    if width * height > max_pixels {
        return Err(PixelError::TooLarge {
            width,
            height,
            limit: max_pixels,
        });
    }
    Ok(())
}

fn raw_len_ok(
    format: &'static str,
    len: usize,
    width: u32,
    height: u32,
    bytes_per_pixel: usize,
    max_pixels: u64,
) -> Result<(), PixelError> {
    check_size(width as u64, height as u64, max_pixels)?;
    if len != width as usize * height as usize * bytes_per_pixel {
        return Err(PixelError::BadLength {
            format,
            len,
            width,
            height,
        });
    }
    Ok(())
}

/// Whether a JPEG file has an end-of-image marker (`FF D9`) after its last start-of-scan
/// (`FF DA`). Inside entropy-coded data `FF` is followed only by `00` or a restart marker,
/// so a marker found there is real; a file cut inside a scan has none.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let marker = |at: usize, code: u8| bytes[at] == 0xFF && bytes[at + 1] == code;
    let Some(last_scan) = (0..bytes.len().saturating_sub(1))
        .rev()
        .find(|&i| marker(i, 0xDA))
    else {
        return false;
    };
    (last_scan + 2..bytes.len().saturating_sub(1)).any(|i| marker(i, 0xD9))
}

/// A PNG's `PLTE` chunk length that is not a whole number of RGB entries, if it has one
/// (chunks are walked up to the first `IDAT`; a malformed layout is left to the decoder).
///
/// The png crate (0.18.1) panics expanding such a palette (found by the fuzzer, `cargo
/// bench -p farsight-tests --bench fuzz`, target `pixels`); the format requires
/// `PLTE` to hold 3 bytes per entry.
fn bad_png_palette(bytes: &[u8]) -> Option<usize> {
    let mut at: usize = 8;
    while let Some(head) = bytes.get(at..at.saturating_add(8)) {
        let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        match &head[4..8] {
            b"PLTE" if !len.is_multiple_of(3) => return Some(len),
            b"IDAT" => return None,
            _ => at = at.saturating_add(12).saturating_add(len),
        }
    }
    None
}

fn decode_file(
    bytes: &[u8],
    format: ImageFormat,
    max_pixels: u64,
) -> Result<image::DynamicImage, PixelError> {
    let name = if format == ImageFormat::Png {
        "png"
    } else {
        "jpeg"
    };
    let undecodable = |e: image::ImageError| PixelError::Undecodable {
        format: name,
        reason: decoder_message(&e),
    };
    if format == ImageFormat::Jpeg && !jpeg_is_complete(bytes) {
        // The decoder fills a cut-off scan with grey and reports success.
        return Err(PixelError::Undecodable {
            format: name,
            reason: "the file is truncated: no end-of-image marker after its last scan".into(),
        });
    }
    if format == ImageFormat::Png
        && let Some(len) = bad_png_palette(bytes)
    {
        return Err(PixelError::Undecodable {
            format: name,
            reason: format!("PLTE chunk of {len} bytes is not a whole number of RGB entries"),
        });
    }
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut limits = Limits::default();
    limits.max_alloc = Some(max_pixels.saturating_mul(8));
    reader.limits(limits);
    let decoder = reader.into_decoder().map_err(undecodable)?;
    let (w, h) = decoder.dimensions();
    check_size(w as u64, h as u64, max_pixels)?;
    image::DynamicImage::from_decoder(decoder).map_err(undecodable)
}

/// The `(width, height)` an image declares, read from a PNG or JPEG file's header alone
/// (nothing is decoded), or from a raw buffer's fields.
pub fn dimensions(image: &ImageData) -> Result<(u32, u32), PixelError> {
    let file = |data: &[u8], format, name| {
        ImageReader::with_format(Cursor::new(data), format)
            .into_dimensions()
            .map_err(|e| PixelError::Undecodable {
                format: name,
                reason: decoder_message(&e),
            })
    };
    match image {
        ImageData::Png { data } => file(data, ImageFormat::Png, "png"),
        ImageData::Jpeg { data } => file(data, ImageFormat::Jpeg, "jpeg"),
        ImageData::Rgb8 { width, height, .. }
        | ImageData::Gray8 { width, height, .. }
        | ImageData::DisparityF32Le { width, height, .. } => Ok((*width, *height)),
    }
}

/// A decoder's error as a sentence for people: the `png` crate writes a chunk's type as
/// its `Debug` form (`ChunkType { type: IDAT, critical: true, ... }`); it becomes the
/// type alone (`IDAT`).
pub fn decoder_message(error: &image::ImageError) -> String {
    let mut message = error.to_string();
    const CHUNK: &str = "ChunkType { type: ";
    while let Some(start) = message.find(CHUNK) {
        let rest = &message[start + CHUNK.len()..];
        let Some(end) = rest.find(" }") else { break };
        let kind = rest[..end].split(',').next().unwrap_or_default().trim();
        let kind = format!("`{}`", kind.escape_default());
        message.replace_range(start..start + CHUNK.len() + end + 2, &kind);
    }
    message
}

/// A pixel format as people name it (`ColorType` has only `Debug`, e.g. `L8`).
fn color_name(color: image::ColorType) -> &'static str {
    use image::ColorType::*;
    match color {
        L8 => "8-bit grey",
        La8 => "8-bit grey with alpha",
        Rgb8 => "8-bit RGB",
        Rgba8 => "8-bit RGBA",
        L16 => "16-bit grey",
        La16 => "16-bit grey with alpha",
        Rgb16 => "16-bit RGB",
        Rgba16 => "16-bit RGBA",
        Rgb32F => "32-bit float RGB",
        Rgba32F => "32-bit float RGBA",
        _ => "another pixel format",
    }
}

/// Decodes a colour (or grey) image to 8-bit RGB.
pub fn decode_rgb(image: &ImageData, max_pixels: u64) -> Result<Pixels, PixelError> {
    let (width, height, data) = match image {
        ImageData::Png { data } | ImageData::Jpeg { data } => {
            let format = if matches!(image, ImageData::Png { .. }) {
                ImageFormat::Png
            } else {
                ImageFormat::Jpeg
            };
            let rgb = decode_file(data, format, max_pixels)?.into_rgb8();
            (rgb.width(), rgb.height(), rgb.into_raw())
        }
        ImageData::Rgb8 {
            width,
            height,
            data,
        } => {
            raw_len_ok("rgb8", data.len(), *width, *height, 3, max_pixels)?;
            (*width, *height, data.clone())
        }
        ImageData::Gray8 {
            width,
            height,
            data,
        } => {
            raw_len_ok("gray8", data.len(), *width, *height, 1, max_pixels)?;
            (
                *width,
                *height,
                data.iter().flat_map(|&g| [g, g, g]).collect(),
            )
        }
        ImageData::DisparityF32Le { .. } => {
            return Err(PixelError::Undecodable {
                format: "disparity_f32_le",
                reason: "a disparity map is not a colour image".into(),
            });
        }
    };
    Ok(Pixels {
        width: width as usize,
        height: height as usize,
        channels: 3,
        data,
    })
}

/// Decodes a disparity map: a 16-bit grey PNG (value / 256, 0 = invalid) or raw f32
/// (non-finite or `<= 0` = invalid). Invalid pixels become NaN.
pub fn decode_disparity(image: &ImageData, max_pixels: u64) -> Result<DisparityMap, PixelError> {
    match image {
        ImageData::Png { data } => {
            let img = decode_file(data, ImageFormat::Png, max_pixels)?;
            let grey16 = match img {
                image::DynamicImage::ImageLuma16(g) => g,
                other => {
                    return Err(PixelError::Undecodable {
                        format: "png",
                        reason: format!(
                            "disparity PNG must be 16-bit grey, found {}",
                            color_name(other.color())
                        ),
                    });
                }
            };
            let (w, h) = grey16.dimensions();
            let data = grey16
                .into_raw()
                .into_iter()
                .map(|v| {
                    if v == 0 {
                        f32::NAN
                    } else {
                        v as f32 / DISPARITY_PNG_SCALE
                    }
                })
                .collect();
            Ok(DisparityMap {
                width: w as usize,
                height: h as usize,
                data,
            })
        }
        ImageData::DisparityF32Le {
            width,
            height,
            data,
        } => {
            raw_len_ok(
                "disparity_f32_le",
                data.len(),
                *width,
                *height,
                4,
                max_pixels,
            )?;
            let data = data
                .chunks_exact(4)
                .map(|b| {
                    let d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    if d.is_finite() && d > 0.0 {
                        d
                    } else {
                        f32::NAN
                    }
                })
                .collect();
            Ok(DisparityMap {
                width: *width as usize,
                height: *height as usize,
                data,
            })
        }
        other => Err(PixelError::NotADisparity(other.format_name())),
    }
}

/// Raw little-endian f32 [`ImageData`] from a disparity buffer (NaN stays NaN).
pub fn disparity_f32_le(width: usize, height: usize, disparity: &[f32]) -> ImageData {
    ImageData::DisparityF32Le {
        width: width as u32,
        height: height as u32,
        data: disparity.iter().flat_map(|d| d.to_le_bytes()).collect(),
    }
}

/// Encodes a disparity map as a 16-bit grey PNG (value = round(d x 256), 0 = invalid or
/// non-positive; values above 255.996 saturate).
pub fn encode_disparity_png(width: usize, height: usize, disparity: &[f32]) -> Vec<u8> {
    let values: Vec<u16> = disparity
        .iter()
        .map(|&d| {
            if d.is_finite() && d > 0.0 {
                (d * DISPARITY_PNG_SCALE)
                    .round()
                    .clamp(1.0, u16::MAX as f32) as u16
            } else {
                0
            }
        })
        .collect();
    let img =
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width as u32, height as u32, values)
            .expect("buffer length matches width * height");
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
        .expect("PNG encoding to memory cannot fail");
    out
}

/// Encodes a label mask (codes 0/1/2) as an 8-bit grey PNG holding the codes themselves.
pub fn encode_mask_png(width: usize, height: usize, mask: &[u8]) -> Vec<u8> {
    encode_grey_png(width, height, mask.to_vec())
}

/// Encodes 8-bit grey pixels as a PNG.
pub fn encode_grey_png(width: usize, height: usize, grey: Vec<u8>) -> Vec<u8> {
    let img = image::GrayImage::from_raw(width as u32, height as u32, grey)
        .expect("buffer length matches width * height");
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
        .expect("PNG encoding to memory cannot fail");
    out
}

/// Encodes 8-bit RGB pixels as a PNG.
pub fn encode_rgb_png(width: usize, height: usize, rgb: Vec<u8>) -> Vec<u8> {
    let img = image::RgbImage::from_raw(width as u32, height as u32, rgb)
        .expect("buffer length matches width * height * 3");
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
        .expect("PNG encoding to memory cannot fail");
    out
}

/// Encodes 8-bit RGB pixels as a baseline JPEG of `quality` (clamped to 1..=100).
pub fn encode_rgb_jpeg(width: usize, height: usize, rgb: &[u8], quality: u8) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
        .encode(
            rgb,
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .expect("JPEG encoding of a matching buffer to memory cannot fail");
    out
}

/// Decodes an 8-bit label PNG (codes 0/1/2; any other value becomes unknown).
pub fn decode_labels(png: &[u8], max_pixels: u64) -> Result<Pixels, PixelError> {
    let grey = decode_file(png, ImageFormat::Png, max_pixels)?.into_luma8();
    let (w, h) = grey.dimensions();
    let data = grey
        .into_raw()
        .into_iter()
        .map(|v| {
            if v == GROUND || v == OBSTACLE {
                v
            } else {
                UNKNOWN
            }
        })
        .collect();
    Ok(Pixels {
        width: w as usize,
        height: h as usize,
        channels: 1,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disparity_png_round_trips_at_1_over_256() {
        let d = [0.0, f32::NAN, 1.5, 63.75, 100.1];
        let png = encode_disparity_png(5, 1, &d);
        let back = decode_disparity(&ImageData::Png { data: png }, DEFAULT_MAX_PIXELS).unwrap();
        assert!(back.data[0].is_nan() && back.data[1].is_nan());
        assert_eq!(back.data[2], 1.5);
        assert_eq!(back.data[3], 63.75);
        assert!((back.data[4] - 100.1).abs() <= 0.5 / 256.0);
    }

    #[test]
    fn a_truncated_jpeg_is_refused() {
        let (w, h) = (64u32, 48u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new(&mut jpeg)
            .encode(&rgb, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        let whole = decode_rgb(&ImageData::Jpeg { data: jpeg.clone() }, DEFAULT_MAX_PIXELS);
        assert_eq!(whole.unwrap().width, w as usize);
        for cut in [jpeg.len() / 3, jpeg.len() - 2] {
            let truncated = ImageData::Jpeg {
                data: jpeg[..cut].to_vec(),
            };
            assert!(
                matches!(
                    decode_rgb(&truncated, DEFAULT_MAX_PIXELS),
                    Err(PixelError::Undecodable { .. })
                ),
                "cut at {cut} of {}",
                jpeg.len()
            );
        }
    }

    /// A JPEG decodes to the `image` crate's pixels, a grey one as RGB, and one over the
    /// pixel limit is refused from its headers.
    #[test]
    fn jpeg_decodes_as_the_image_crate_does() {
        let (w, h) = (96u32, 40u32);
        let encode = |data: &[u8], color| {
            let mut jpeg = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
                .encode(data, w, h, color)
                .unwrap();
            jpeg
        };
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 13 % 241) as u8).collect();
        let grey: Vec<u8> = (0..w * h).map(|i| (i * 5 % 233) as u8).collect();
        for jpeg in [
            encode(&rgb, image::ExtendedColorType::Rgb8),
            encode(&grey, image::ExtendedColorType::L8),
        ] {
            let ours = decode_rgb(&ImageData::Jpeg { data: jpeg.clone() }, DEFAULT_MAX_PIXELS)
                .expect("decodes");
            let theirs = image::load_from_memory(&jpeg).unwrap().into_rgb8();
            assert_eq!((ours.width, ours.height), (w as usize, h as usize));
            assert_eq!(ours.data, theirs.into_raw());
            assert!(matches!(
                decode_rgb(&ImageData::Jpeg { data: jpeg }, u64::from(w * h) - 1),
                Err(PixelError::TooLarge { .. })
            ));
        }
    }

    #[test]
    fn raw_buffers_are_length_checked() {
        let bad = ImageData::Rgb8 {
            width: 2,
            height: 2,
            data: vec![0; 11],
        };
        assert!(matches!(
            decode_rgb(&bad, DEFAULT_MAX_PIXELS),
            Err(PixelError::BadLength { .. })
        ));
        let big = ImageData::Gray8 {
            width: 100,
            height: 100,
            data: vec![0; 10_000],
        };
        assert!(matches!(
            decode_rgb(&big, 99),
            Err(PixelError::TooLarge { .. })
        ));
    }

    #[test]
    fn garbage_is_undecodable_not_a_panic() {
        let junk = ImageData::Png {
            data: b"not a png".to_vec(),
        };
        assert!(matches!(
            decode_rgb(&junk, DEFAULT_MAX_PIXELS),
            Err(PixelError::Undecodable { .. })
        ));
        assert!(matches!(
            decode_disparity(&ImageData::Jpeg { data: vec![] }, DEFAULT_MAX_PIXELS),
            Err(PixelError::NotADisparity("jpeg"))
        ));
    }

    /// A 1x1 palette PNG whose `PLTE` chunk has `palette_len` bytes of entry 0 = grey 7.
    fn palette_png(palette_len: usize) -> Vec<u8> {
        fn crc32(bytes: &[u8]) -> u32 {
            let mut crc = !0u32;
            for &b in bytes {
                crc ^= b as u32;
                for _ in 0..8 {
                    crc = if crc & 1 == 1 {
                        (crc >> 1) ^ 0xEDB8_8320
                    } else {
                        crc >> 1
                    };
                }
            }
            !crc
        }
        fn chunk(out: &mut Vec<u8>, kind: &[u8], data: &[u8]) {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let start = out.len();
            out.extend_from_slice(kind);
            out.extend_from_slice(data);
            let crc = crc32(&out[start..]);
            out.extend_from_slice(&crc.to_be_bytes());
        }
        // The IDAT of a 1x1 grey PNG: one scanline, filter 0 and index 0, as palette data.
        let grey = encode_grey_png(1, 1, vec![0]);
        let idat_at = grey.windows(4).position(|w| w == b"IDAT").unwrap();
        let idat_len = u32::from_be_bytes(grey[idat_at - 4..idat_at].try_into().unwrap());
        let idat = &grey[idat_at + 4..idat_at + 4 + idat_len as usize];
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        chunk(&mut png, b"IHDR", &[0, 0, 0, 1, 0, 0, 0, 1, 8, 3, 0, 0, 0]);
        chunk(&mut png, b"PLTE", &vec![7; palette_len]);
        chunk(&mut png, b"IDAT", idat);
        chunk(&mut png, b"IEND", &[]);
        png
    }

    #[test]
    fn a_palette_of_partial_entries_is_undecodable_not_a_panic() {
        // Found by the fuzzer: a 4- or 10-byte PLTE panicked inside the png crate.
        let whole = decode_rgb(
            &ImageData::Png {
                data: palette_png(3),
            },
            DEFAULT_MAX_PIXELS,
        );
        assert_eq!(whole.unwrap().data, [7, 7, 7]);
        for len in [1, 4, 10] {
            let image = ImageData::Png {
                data: palette_png(len),
            };
            assert!(
                matches!(
                    decode_rgb(&image, DEFAULT_MAX_PIXELS),
                    Err(PixelError::Undecodable { .. })
                ),
                "PLTE of {len} bytes"
            );
            assert!(decode_labels(&palette_png(len), DEFAULT_MAX_PIXELS).is_err());
        }
    }

    #[test]
    fn raw_f32_disparity_marks_non_positive_invalid() {
        let img = disparity_f32_le(3, 1, &[2.5, -1.0, f32::INFINITY]);
        let d = decode_disparity(&img, DEFAULT_MAX_PIXELS).unwrap();
        assert_eq!(d.data[0], 2.5);
        assert!(d.data[1].is_nan() && d.data[2].is_nan());
    }
}
