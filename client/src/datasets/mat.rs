//! A focused reader for MATLAB level-5 MAT-files: numeric, logical and char arrays.
//!
//! Why not a crate: the LAGR files must be read both as MATLAB writes them (zlib-compressed
//! elements, `MATLAB 5.0 MAT-file, Platform: ...` header text) and as scipy writes them
//! (uncompressed, no comma after `MAT-file`); the crates tried either reject scipy's header
//! text (matrw) or pull in far more than the four arrays needed here. The format is small:
//!
//! - a 128-byte header: 116 bytes of text, 8 bytes of subsystem offset, a version (0x0100)
//!   and the endian indicator `IM` (little-endian file) or `MI` (big-endian file);
//! - then tagged data elements: a tag is `(type: u32, bytes: u32)` followed by the data,
//!   padded to 8 bytes; in the *small element* form the tag's upper 16 bits hold the byte
//!   count, the lower 16 bits the type, and up to 4 data bytes sit in the tag itself;
//! - `miCOMPRESSED` (15) holds a zlib stream inflating to one more element;
//! - `miMATRIX` (14) holds sub-elements: array flags (class in the low byte, logical flag
//!   0x0200, complex flag 0x0800), dimensions, name, real part (and imaginary part).
//!   The real part's storage type may be narrower than the class: MATLAB stores a
//!   `double` array of small integers as `miUINT8`, for instance. Values are kept in their
//!   storage type and converted on access.
//!
//! Arrays are column-major: for MATLAB dims `[d0, d1, d2]` element `(i, j, k)` sits at
//! `i + d0 * (j + d1 * k)`.
//!
//! Cell, struct, object and sparse arrays are skipped whole (by their tag's length), as are
//! arrays whose names the caller does not ask for; compressed elements are inflated only
//! far enough to read the name of an unwanted array.

use std::io::Read;

use flate2::read::ZlibDecoder;

/// Largest inflated size accepted for one compressed element (1 GiB), a guard against
/// zip bombs; a 640x480x3 double array is 7 MiB.
pub const MAX_INFLATED_BYTES: u64 = 1 << 30;

const HEADER_LEN: usize = 128;
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

const FLAG_LOGICAL: u32 = 0x0200;

/// The MATLAB class of an array (`mxCLASS`), as recorded in its array flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatClass {
    /// `char`.
    Char,
    /// `double`.
    Double,
    /// `single`.
    Single,
    /// `int8`.
    Int8,
    /// `uint8` (also the class of `logical` arrays, which carry the logical flag).
    Uint8,
    /// `int16`.
    Int16,
    /// `uint16`.
    Uint16,
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `int64`.
    Int64,
    /// `uint64`.
    Uint64,
}

impl MatClass {
    fn from_code(code: u32) -> Option<MatClass> {
        Some(match code {
            4 => MatClass::Char,
            6 => MatClass::Double,
            7 => MatClass::Single,
            8 => MatClass::Int8,
            9 => MatClass::Uint8,
            10 => MatClass::Int16,
            11 => MatClass::Uint16,
            12 => MatClass::Int32,
            13 => MatClass::Uint32,
            14 => MatClass::Int64,
            15 => MatClass::Uint64,
            _ => return None,
        })
    }

    /// True for `double` and `single`.
    pub fn is_float(self) -> bool {
        matches!(self, MatClass::Double | MatClass::Single)
    }
}

/// The real part of an array in its storage type.
#[derive(Debug, Clone, PartialEq)]
pub enum MatValues {
    /// `miINT8`.
    I8(Vec<i8>),
    /// `miUINT8`.
    U8(Vec<u8>),
    /// `miINT16`.
    I16(Vec<i16>),
    /// `miUINT16`.
    U16(Vec<u16>),
    /// `miINT32`.
    I32(Vec<i32>),
    /// `miUINT32`.
    U32(Vec<u32>),
    /// `miINT64`.
    I64(Vec<i64>),
    /// `miUINT64`.
    U64(Vec<u64>),
    /// `miSINGLE`.
    F32(Vec<f32>),
    /// `miDOUBLE`.
    F64(Vec<f64>),
}

impl MatValues {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            MatValues::I8(v) => v.len(),
            MatValues::U8(v) => v.len(),
            MatValues::I16(v) => v.len(),
            MatValues::U16(v) => v.len(),
            MatValues::I32(v) => v.len(),
            MatValues::U32(v) => v.len(),
            MatValues::I64(v) => v.len(),
            MatValues::U64(v) => v.len(),
            MatValues::F32(v) => v.len(),
            MatValues::F64(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i` as `f64` (exact for every storage type but 64-bit integers beyond 2^53).
    ///
    /// # Panics
    /// When `i >= self.len()`.
    pub fn get_f64(&self, i: usize) -> f64 {
        match self {
            MatValues::I8(v) => v[i] as f64,
            MatValues::U8(v) => v[i] as f64,
            MatValues::I16(v) => v[i] as f64,
            MatValues::U16(v) => v[i] as f64,
            MatValues::I32(v) => v[i] as f64,
            MatValues::U32(v) => v[i] as f64,
            MatValues::I64(v) => v[i] as f64,
            MatValues::U64(v) => v[i] as f64,
            MatValues::F32(v) => v[i] as f64,
            MatValues::F64(v) => v[i],
        }
    }

    /// Every value converted to `f64`.
    pub fn to_f64(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.get_f64(i)).collect()
    }
}

/// One array read from a MAT-file.
#[derive(Debug, Clone, PartialEq)]
pub struct MatArray {
    /// Variable name.
    pub name: String,
    /// MATLAB class.
    pub class: MatClass,
    /// True for `logical` arrays.
    pub logical: bool,
    /// MATLAB dimensions, e.g. `[640, 480, 3]`.
    pub dims: Vec<usize>,
    /// Real part, column-major, `dims.iter().product()` values (for `char` arrays the
    /// character codes).
    pub values: MatValues,
}

impl MatArray {
    /// The text of a `char` array, rows concatenated in column-major order (a `1 x n`
    /// string reads as written); `None` for other classes.
    pub fn text(&self) -> Option<String> {
        if self.class != MatClass::Char {
            return None;
        }
        Some(
            (0..self.values.len())
                .map(|i| char::from_u32(self.values.get_f64(i) as u32).unwrap_or('\u{fffd}'))
                .collect(),
        )
    }
}

/// Why a MAT-file could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MatError {
    /// Not a level-5 MAT-file (too short, or no `IM`/`MI` endian indicator).
    #[error("not a MATLAB v5 MAT-file: {0}")]
    NotMat(String),
    /// An element runs past the end of its container.
    #[error("truncated data element at byte {offset}")]
    Truncated {
        /// Offset of the element within its container (the file, or an inflated element).
        offset: usize,
    },
    /// A compressed element does not inflate.
    #[error("compressed element at byte {offset}: {reason}")]
    Inflate {
        /// Offset of the element within the file.
        offset: usize,
        /// Decoder message.
        reason: String,
    },
    /// An array is malformed (missing sub-elements, value count not matching its dims).
    #[error("array `{name}`: {reason}")]
    BadArray {
        /// Variable name (empty when the name itself could not be read).
        name: String,
        /// What is wrong.
        reason: String,
    },
}

/// Reads the numeric, logical and char arrays of a MAT-file whose names `wanted` accepts.
///
/// Other array kinds (cell, struct, sparse, object) and other element types are skipped.
/// The header text is not interpreted beyond the endian indicator, so MATLAB's and
/// scipy's files both read.
pub fn read_arrays(bytes: &[u8], wanted: &dyn Fn(&str) -> bool) -> Result<Vec<MatArray>, MatError> {
    if bytes.len() < HEADER_LEN {
        return Err(MatError::NotMat(format!(
            "{} bytes, shorter than the 128-byte header",
            bytes.len()
        )));
    }
    let endian = match &bytes[126..128] {
        b"IM" => Endian::Little,
        b"MI" => Endian::Big,
        other => {
            return Err(MatError::NotMat(format!(
                "endian indicator is \"{}\", expected \"IM\" or \"MI\"",
                other.escape_ascii()
            )));
        }
    };
    let mut arrays = Vec::new();
    let mut offset = HEADER_LEN;
    while offset < bytes.len() {
        // Trailing padding shorter than a tag is tolerated.
        if bytes.len() - offset < 8 {
            break;
        }
        let tag = Tag::read(bytes, offset, endian)?;
        let data = &bytes[tag.data_start..tag.data_start + tag.len];
        match tag.kind {
            MI_MATRIX => {
                if let Some(array) = parse_matrix(data, endian, wanted)? {
                    arrays.push(array);
                }
            }
            MI_COMPRESSED => {
                if let Some(array) = inflate_matrix(data, offset, endian, wanted)? {
                    arrays.push(array);
                }
            }
            _ => {}
        }
        // A compressed element's length is exact; other elements are padded to 8 bytes.
        offset = if tag.kind == MI_COMPRESSED {
            tag.data_start + tag.len
        } else {
            tag.next
        };
    }
    Ok(arrays)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Endian {
    Little,
    Big,
}

impl Endian {
    fn u32(self, b: &[u8]) -> u32 {
        let b = [b[0], b[1], b[2], b[3]];
        match self {
            Endian::Little => u32::from_le_bytes(b),
            Endian::Big => u32::from_be_bytes(b),
        }
    }
}

/// A data element's tag, resolved to where its data lies.
struct Tag {
    kind: u32,
    len: usize,
    data_start: usize,
    /// Offset of the next element (data padded to 8 bytes).
    next: usize,
}

impl Tag {
    fn read(buf: &[u8], offset: usize, endian: Endian) -> Result<Tag, MatError> {
        let truncated = MatError::Truncated { offset };
        let head = buf.get(offset..offset + 8).ok_or(truncated.clone())?;
        let first = endian.u32(&head[..4]);
        // Small element: the upper 16 bits hold the byte count (1..=4), data in the tag.
        let small = first >> 16;
        let (kind, len, data_start, next) = if small != 0 {
            if small > 4 {
                return Err(MatError::BadArray {
                    name: String::new(),
                    reason: format!("small data element of {small} bytes at byte {offset}"),
                });
            }
            (first & 0xffff, small as usize, offset + 4, offset + 8)
        } else {
            let len = endian.u32(&head[4..8]) as usize;
            let start = offset + 8;
            (first, len, start, start + len.div_ceil(8) * 8)
        };
        if data_start + len > buf.len() {
            return Err(truncated);
        }
        Ok(Tag {
            kind,
            len,
            data_start,
            next: next.min(buf.len()),
        })
    }
}

/// Inflates a compressed element: first only far enough to read the array's name, then,
/// when the array is wanted, the rest.
fn inflate_matrix(
    compressed: &[u8],
    offset: usize,
    endian: Endian,
    wanted: &dyn Fn(&str) -> bool,
) -> Result<Option<MatArray>, MatError> {
    let inflate_err = |e: std::io::Error| MatError::Inflate {
        offset,
        reason: e.to_string(),
    };
    let mut decoder = ZlibDecoder::new(compressed).take(MAX_INFLATED_BYTES + 1);
    let mut buf = Vec::new();
    // Tag, flags, dims of up to 60 dimensions and a name of up to 255 bytes fit in 1 KiB.
    (&mut decoder)
        .take(1024)
        .read_to_end(&mut buf)
        .map_err(inflate_err)?;
    if buf.len() < 8 {
        return Err(MatError::Inflate {
            offset,
            reason: "inflates to less than one element tag".into(),
        });
    }
    let kind = endian.u32(&buf[..4]);
    if kind != MI_MATRIX {
        return Ok(None);
    }
    match matrix_header(&buf[8..], endian) {
        Ok(Some(header)) if !wanted(&header.name) => return Ok(None),
        Ok(None) => return Ok(None),
        _ => {}
    }
    decoder.read_to_end(&mut buf).map_err(inflate_err)?;
    if buf.len() as u64 > MAX_INFLATED_BYTES {
        return Err(MatError::Inflate {
            offset,
            reason: format!("inflates to more than {MAX_INFLATED_BYTES} bytes"),
        });
    }
    let tag = Tag::read(&buf, 0, endian)?;
    parse_matrix(
        &buf[tag.data_start..tag.data_start + tag.len],
        endian,
        wanted,
    )
}

/// Flags, dims and name of a matrix, and where its real part starts.
struct MatrixHeader {
    class: MatClass,
    logical: bool,
    dims: Vec<usize>,
    name: String,
    real_offset: usize,
}

/// Reads a matrix's header sub-elements; `None` for classes this reader skips.
fn matrix_header(data: &[u8], endian: Endian) -> Result<Option<MatrixHeader>, MatError> {
    let bad = |reason: &str| MatError::BadArray {
        name: String::new(),
        reason: reason.to_owned(),
    };
    if data.is_empty() {
        // An empty miMATRIX element is how MATLAB writes an empty array placeholder.
        return Ok(None);
    }
    let flags = Tag::read(data, 0, endian)?;
    if flags.len < 8 {
        return Err(bad("array flags shorter than 8 bytes"));
    }
    let word = endian.u32(&data[flags.data_start..]);
    let Some(class) = MatClass::from_code(word & 0xff) else {
        return Ok(None);
    };
    let logical = word & FLAG_LOGICAL != 0;
    let dims_tag = Tag::read(data, flags.next, endian)?;
    if dims_tag.kind != MI_INT32 || dims_tag.len % 4 != 0 || dims_tag.len == 0 {
        return Err(bad("dimensions are not an int32 vector"));
    }
    let dims = data[dims_tag.data_start..dims_tag.data_start + dims_tag.len]
        .chunks_exact(4)
        .map(|c| {
            let d = endian.u32(c) as i32;
            usize::try_from(d).map_err(|_| bad("negative dimension"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let name_tag = Tag::read(data, dims_tag.next, endian)?;
    let name_bytes = &data[name_tag.data_start..name_tag.data_start + name_tag.len];
    let name = String::from_utf8_lossy(name_bytes)
        .trim_end_matches('\0')
        .to_owned();
    Ok(Some(MatrixHeader {
        class,
        logical,
        dims,
        name,
        real_offset: name_tag.next,
    }))
}

/// Parses a `miMATRIX` element's data into an array, if its class is read and its name wanted.
fn parse_matrix(
    data: &[u8],
    endian: Endian,
    wanted: &dyn Fn(&str) -> bool,
) -> Result<Option<MatArray>, MatError> {
    let Some(header) = matrix_header(data, endian)? else {
        return Ok(None);
    };
    if !wanted(&header.name) {
        return Ok(None);
    }
    let bad = |reason: String| MatError::BadArray {
        name: header.name.clone(),
        reason,
    };
    let count = header
        .dims
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| bad("dimensions overflow".into()))?;
    let real = Tag::read(data, header.real_offset, endian)?;
    let bytes = &data[real.data_start..real.data_start + real.len];
    let values = decode_values(real.kind, bytes, endian)
        .ok_or_else(|| bad(format!("unsupported storage type {}", real.kind)))?;
    if values.len() != count {
        return Err(bad(format!(
            "{} values for dims {:?} ({count} expected)",
            values.len(),
            header.dims
        )));
    }
    Ok(Some(MatArray {
        name: header.name,
        class: header.class,
        logical: header.logical,
        dims: header.dims,
        values,
    }))
}

/// Decodes a numeric data element; `None` for types that are not numeric or text.
fn decode_values(kind: u32, bytes: &[u8], endian: Endian) -> Option<MatValues> {
    macro_rules! words {
        ($ty:ty, $n:literal) => {
            bytes
                .chunks_exact($n)
                .map(|c| {
                    let a: [u8; $n] = c.try_into().expect("chunk of exact size");
                    match endian {
                        Endian::Little => <$ty>::from_le_bytes(a),
                        Endian::Big => <$ty>::from_be_bytes(a),
                    }
                })
                .collect()
        };
    }
    Some(match kind {
        MI_INT8 => MatValues::I8(bytes.iter().map(|&b| b as i8).collect()),
        MI_UINT8 | MI_UTF8 => MatValues::U8(bytes.to_vec()),
        MI_INT16 => MatValues::I16(words!(i16, 2)),
        MI_UINT16 | MI_UTF16 => MatValues::U16(words!(u16, 2)),
        MI_INT32 => MatValues::I32(words!(i32, 4)),
        MI_UINT32 | MI_UTF32 => MatValues::U32(words!(u32, 4)),
        MI_SINGLE => MatValues::F32(words!(f32, 4)),
        MI_DOUBLE => MatValues::F64(words!(f64, 8)),
        MI_INT64 => MatValues::I64(words!(i64, 8)),
        MI_UINT64 => MatValues::U64(words!(u64, 8)),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-built file: header, one small-element char array, one big-endian-free
    /// double array stored as miUINT8, and a skipped cell array.
    fn tiny_file() -> Vec<u8> {
        let mut out = vec![b' '; 116];
        out[..22].copy_from_slice(b"MATLAB 5.0 MAT-file x ");
        out.extend_from_slice(&[0; 8]);
        out.extend_from_slice(&[0x00, 0x01]);
        out.extend_from_slice(b"IM");
        let element = |kind: u32, data: &[u8]| {
            let mut e = Vec::new();
            e.extend_from_slice(&kind.to_le_bytes());
            e.extend_from_slice(&(data.len() as u32).to_le_bytes());
            e.extend_from_slice(data);
            e.resize(e.len().div_ceil(8) * 8, 0);
            e
        };
        let matrix = |class: u32, dims: &[i32], name: &[u8], real: Vec<u8>| {
            let mut m = element(MI_UINT32, &[class as u8, 0, 0, 0, 0, 0, 0, 0]);
            let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
            m.extend(element(MI_INT32, &dims));
            m.extend(element(MI_INT8, name));
            m.extend(real);
            element(MI_MATRIX, &m)
        };
        // 2x3 double stored as uint8, column-major: [[1, 3, 5], [2, 4, 6]].
        out.extend(matrix(
            6,
            &[2, 3],
            b"a",
            element(MI_UINT8, &[1, 2, 3, 4, 5, 6]),
        ));
        // A cell array (class 1) is skipped.
        out.extend(matrix(1, &[1, 1], b"cell", Vec::new()));
        // 'hi' with the data in a small element: tag (2 bytes, miUTF8) + "hi" + padding.
        let mut small = Vec::new();
        small.extend_from_slice(&((2u32 << 16) | MI_UTF8).to_le_bytes());
        small.extend_from_slice(b"hi\0\0");
        out.extend(matrix(4, &[1, 2], b"s", small));
        out
    }

    #[test]
    fn reads_numeric_and_char_arrays_and_skips_cells() {
        let arrays = read_arrays(&tiny_file(), &|_| true).unwrap();
        assert_eq!(arrays.len(), 2);
        assert_eq!(arrays[0].name, "a");
        assert_eq!(arrays[0].class, MatClass::Double);
        assert_eq!(arrays[0].dims, vec![2, 3]);
        // Element (1, 2) (0-based) of a 2x3 column-major array is at 1 + 2 * 2.
        assert_eq!(arrays[0].values.get_f64(1 + 2 * 2), 6.0);
        assert_eq!(arrays[1].text().as_deref(), Some("hi"));
    }

    #[test]
    fn unwanted_names_are_skipped() {
        let arrays = read_arrays(&tiny_file(), &|n| n == "s").unwrap();
        assert_eq!(arrays.len(), 1);
        assert_eq!(arrays[0].name, "s");
    }

    #[test]
    fn truncation_and_bad_headers_are_errors() {
        let file = tiny_file();
        assert!(matches!(
            read_arrays(&file[..100], &|_| true),
            Err(MatError::NotMat(_))
        ));
        let mut wrong_endian = file.clone();
        wrong_endian[126..128].copy_from_slice(b"XX");
        assert!(matches!(
            read_arrays(&wrong_endian, &|_| true),
            Err(MatError::NotMat(_))
        ));
        assert!(matches!(
            read_arrays(&file[..file.len() - 12], &|_| true),
            Err(MatError::Truncated { .. })
        ));
    }

    #[test]
    fn corrupt_compressed_element_is_an_inflate_error() {
        let mut file = tiny_file()[..128].to_vec();
        file.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
        file.extend_from_slice(&8u32.to_le_bytes());
        file.extend_from_slice(b"garbage!");
        assert!(matches!(
            read_arrays(&file, &|_| true),
            Err(MatError::Inflate { .. })
        ));
    }
}
