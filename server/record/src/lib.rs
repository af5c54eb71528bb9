//! Recordings: every processed frame's image, mask overlay, cost grid and figures in an
//! MCAP file that Foxglove opens (`farsight-server serve --record FILE.mcap`,
//! `farsight-replay ... --record FILE.mcap`).
//!
//! Per vehicle `V`, four channels, all with JSON messages (`message_encoding = "json"`)
//! and JSON Schemas (`encoding = "jsonschema"`) named as Foxglove's:
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/V/image` | `foxglove.CompressedImage` | the left image (PNG or JPEG as sent; raw pixels as JPEG) |
//! | `/V/overlay` | `foxglove.CompressedImage` | the mask over it, JPEG: ground green, obstacle red |
//! | `/V/costmap` | `foxglove.Grid` | the cost grid, one `int8` field `cost` per cell, in frame `V/ground` |
//! | `/V/figures` | `farsight.Figures` | support vectors, weights, timings, status ([`Figures`]); its schema in the subset Foxglove reads ([`foxglove_schema`]: no `$ref`, no alternatives) |
//!
//! Byte fields are base64 in JSON, as Foxglove's JSON schemas say. A message's log time
//! is the frame's capture time (`timestamp_ns`), or the time it was recorded when the
//! frame has none. Chunks are uncompressed (no zstd/lz4 in the build).
//!
//! **Bounded memory:** frames wait for the writer thread in a queue of
//! [`RECORD_QUEUE`]; when it is full, [`RecordHandle::record`] waits (a recording keeps
//! every frame, so a disk slower than the pipeline slows the pipeline). The writer holds
//! one chunk (1 MiB) and the file's index. At most [`MAX_RECORDED_VEHICLES`] vehicles
//! are recorded (names are the clients' choice); frames of others are counted, not kept.
//!
//! **A complete file:** [`Recorder::finish`] writes the summary and footer; the server
//! calls it in its graceful shutdown (SIGINT, SIGTERM), after the last frame.
//!
//! **A disk that fills:** every frame's messages end their chunk, so the file on disk
//! always ends with a whole frame. The first write that fails (a full disk, an I/O error)
//! stops the recording at once: it is logged, [`Recorder::failure`] says why from then on
//! (the service turns unready and sets a metric), later frames are dropped, and the file
//! is cut back to the end of the last whole frame and closed with a data end record and a
//! footer without a summary section. A reader (the `mcap` crate's `MessageStream`,
//! Foxglove) then reads every message of every frame recorded before the failure and
//! nothing after; [`Recorder::finish`] returns the failure. Before issue 24 the file
//! ended inside a chunk and the `mcap` reader refused it (`RecordLengthLimitExceeded`).
#![deny(missing_docs)]

pub mod foxglove_schema;

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use farsight_proto::{Costmap, Frame, FrameResult, ImageData};
use serde_json::{Value, json};

use farsight_core::render::{self, Figures};

/// Frames that may wait for the writer.
pub const RECORD_QUEUE: usize = 8;
/// Most vehicles a recording keeps.
pub const MAX_RECORDED_VEHICLES: usize = 1024;

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP writer refused.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// A write failed earlier; the file holds the frames recorded before it.
    #[error("{path}: the recording stopped after {frames} frames: {cause}")]
    Stopped {
        /// The file.
        path: PathBuf,
        /// Frames kept in the file.
        frames: u64,
        /// The first failure.
        cause: String,
    },
    /// The writer thread stopped unexpectedly.
    #[error("{0}: the recording thread panicked")]
    Panicked(PathBuf),
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordSummary {
    /// Frames recorded.
    pub frames: u64,
    /// Messages written (up to four per frame).
    pub messages: u64,
    /// Frames not recorded: their vehicle was past [`MAX_RECORDED_VEHICLES`].
    pub unrecorded: u64,
}

/// How frames are drawn into a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordOptions {
    /// JPEG quality of overlays (and of raw images), 1..=100.
    pub jpeg_quality: u8,
    /// Largest image decoded for an overlay, pixels.
    pub max_pixels: u64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            jpeg_quality: render::DEFAULT_JPEG_QUALITY,
            max_pixels: farsight_proto::pixels::DEFAULT_MAX_PIXELS,
        }
    }
}

enum Msg {
    Frame(Arc<Frame>, Box<FrameResult>),
    Finish,
}

/// An MCAP recording being written by its own thread.
#[derive(Debug)]
pub struct Recorder {
    path: PathBuf,
    handle: RecordHandle,
    failure: Arc<OnceLock<String>>,
    thread: JoinHandle<Result<RecordSummary, RecordError>>,
}

/// Hands frames to a [`Recorder`]; cheap to clone (one per worker or replay lane).
#[derive(Debug, Clone)]
pub struct RecordHandle(SyncSender<Msg>);

impl std::fmt::Debug for Msg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Msg::Frame(..) => "Frame",
            Msg::Finish => "Finish",
        })
    }
}

impl Recorder {
    /// Creates (or truncates) `path`, writes the MCAP header and starts the writer thread.
    pub fn create(path: &Path, options: RecordOptions) -> Result<Recorder, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_owned(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let failure = Arc::new(OnceLock::new());
        let writer = Writer::new(path, Counted::new(file), options, Arc::clone(&failure))?;
        let (tx, rx) = sync_channel(RECORD_QUEUE);
        let thread = std::thread::Builder::new()
            .name("farsight-record".into())
            .spawn(move || writer.run(rx))
            .map_err(io)?;
        Ok(Recorder {
            path: path.to_owned(),
            handle: RecordHandle(tx),
            failure,
            thread,
        })
    }

    /// Why the recording stopped, once a write failed (the file keeps what came before).
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    /// A handle that hands frames to this recording.
    pub fn handle(&self) -> RecordHandle {
        self.handle.clone()
    }

    /// Writes every frame handed over so far, then the summary and footer, and closes
    /// the file.
    pub fn finish(self) -> Result<RecordSummary, RecordError> {
        // A send error means the writer already stopped; its result says why.
        let _ = self.handle.0.send(Msg::Finish);
        self.thread
            .join()
            .map_err(|_| RecordError::Panicked(self.path))?
    }
}

impl RecordHandle {
    /// Queues `result` of `frame` for the file, waiting while [`RECORD_QUEUE`] frames
    /// wait already. After [`Recorder::finish`] (or a write error) frames are dropped.
    pub fn record(&self, frame: Arc<Frame>, result: FrameResult) {
        let _ = self.0.send(Msg::Frame(frame, Box::new(result)));
    }
}

/// The channels of one vehicle.
struct Channels {
    image: u16,
    overlay: u16,
    costmap: u16,
    figures: u16,
}

struct Schemas {
    image: u16,
    grid: u16,
    figures: u16,
}

/// The file under the MCAP writer, counting where it is.
struct Counted {
    file: File,
    position: Arc<AtomicU64>,
}

impl Counted {
    fn new(file: File) -> Self {
        Counted {
            file,
            position: Arc::new(AtomicU64::new(0)),
        }
    }
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.position.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let at = self.file.seek(to)?;
        self.position.store(at, Ordering::Relaxed);
        Ok(at)
    }
}

/// The records that close an MCAP file without a summary section: a data end (no CRC),
/// a footer pointing at no summary, the magic.
fn bare_footer() -> Vec<u8> {
    const DATA_END: u8 = 0x0F;
    const FOOTER: u8 = 0x02;
    let mut bytes = vec![DATA_END];
    bytes.extend_from_slice(&4u64.to_le_bytes());
    bytes.extend_from_slice(&0u32.to_le_bytes());
    bytes.push(FOOTER);
    bytes.extend_from_slice(&20u64.to_le_bytes());
    bytes.extend_from_slice(&[0; 20]);
    bytes.extend_from_slice(mcap::MAGIC);
    bytes
}

struct Writer {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<Counted>>,
    /// Where the file's position is (shared with the [`Counted`] under `mcap`).
    position: Arc<AtomicU64>,
    /// The end of the last whole frame on disk.
    whole: u64,
    failure: Arc<OnceLock<String>>,
    options: RecordOptions,
    schemas: Schemas,
    vehicles: HashMap<String, Channels>,
    summary: RecordSummary,
}

impl Writer {
    fn new(
        path: &Path,
        file: Counted,
        options: RecordOptions,
        failure: Arc<OnceLock<String>>,
    ) -> Result<Self, RecordError> {
        let fail = |source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        };
        let position = Arc::clone(&file.position);
        let mut mcap = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("farsight-server ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(fail)?;
        let schema = |mcap: &mut mcap::Writer<_>, name: &str, schema: Value| {
            mcap.add_schema(name, "jsonschema", schema.to_string().as_bytes())
        };
        let schemas = Schemas {
            image: schema(
                &mut mcap,
                "foxglove.CompressedImage",
                compressed_image_schema(),
            )
            .map_err(fail)?,
            grid: schema(&mut mcap, "foxglove.Grid", grid_schema()).map_err(fail)?,
            figures: schema(
                &mut mcap,
                "farsight.Figures",
                foxglove_schema::for_foxglove(
                    &serde_json::to_value(schemars::schema_for!(Figures))
                        .expect("a JSON Schema is JSON"),
                ),
            )
            .map_err(fail)?,
        };
        // The header and schemas on disk: the first whole prefix a failure can go back to.
        mcap.flush().map_err(fail)?;
        let whole = position.load(Ordering::Relaxed);
        Ok(Writer {
            path: path.to_owned(),
            mcap,
            position,
            whole,
            failure,
            options,
            schemas,
            vehicles: HashMap::new(),
            summary: RecordSummary::default(),
        })
    }

    fn fail(&self, source: mcap::McapError) -> RecordError {
        let path = self.path.clone();
        match source {
            // The OS's words ("No space left on device"), not the MCAP writer's.
            mcap::McapError::Io(source) => RecordError::Io { path, source },
            source => RecordError::Mcap { path, source },
        }
    }

    fn run(mut self, frames: Receiver<Msg>) -> Result<RecordSummary, RecordError> {
        // The loop ends on `Finish`, or when every handle is gone.
        while let Ok(Msg::Frame(frame, result)) = frames.recv() {
            if let Err(e) = self.write(&frame, &result) {
                return Err(self.stop(e));
            }
        }
        match self.mcap.finish() {
            Ok(_) => Ok(self.summary),
            Err(e) => {
                let e = self.fail(e);
                Err(self.stop(e))
            }
        }
    }

    /// After the first failed write: reports it, cuts the file back to its last whole
    /// frame and closes it there with [`bare_footer`]; the error [`Recorder::finish`] gives.
    fn stop(self, e: RecordError) -> RecordError {
        let failure = e.to_string();
        tracing::error!(
            frames = self.summary.frames,
            "recording stopped at its first failed write, keeping the frames before it: {failure}"
        );
        let _ = self.failure.set(failure);
        // `Stopped` names the file itself.
        let cause = match &e {
            RecordError::Io { source, .. } => source.to_string(),
            RecordError::Mcap { source, .. } => source.to_string(),
            other => other.to_string(),
        };
        let Writer {
            path,
            mcap,
            whole,
            summary,
            ..
        } = self;
        // Dropping the MCAP writer would try to finish the file; take the file instead,
        // with whatever is still buffered discarded.
        let (counted, _unwritten) = mcap.into_inner().into_parts();
        let mut file = counted.file;
        let closed = file
            .set_len(whole)
            .and_then(|()| file.seek(SeekFrom::Start(whole)))
            .and_then(|_| file.write_all(&bare_footer()))
            .and_then(|()| file.sync_all());
        if let Err(e) = closed {
            tracing::error!(
                "{}: closing the recording after its failure: {e}",
                path.display()
            );
        }
        RecordError::Stopped {
            path,
            frames: summary.frames,
            cause,
        }
    }

    fn channels(&mut self, vehicle: &str) -> Result<Option<&Channels>, RecordError> {
        if !self.vehicles.contains_key(vehicle) {
            if self.vehicles.len() >= MAX_RECORDED_VEHICLES {
                return Ok(None);
            }
            let none = BTreeMap::new();
            let mut channel = |topic: &str, schema: u16| {
                self.mcap
                    .add_channel(schema, &format!("/{vehicle}/{topic}"), "json", &none)
            };
            let made = (|| {
                Ok(Channels {
                    image: channel("image", self.schemas.image)?,
                    overlay: channel("overlay", self.schemas.image)?,
                    costmap: channel("costmap", self.schemas.grid)?,
                    figures: channel("figures", self.schemas.figures)?,
                })
            })()
            .map_err(|e| self.fail(e))?;
            self.vehicles.insert(vehicle.to_owned(), made);
        }
        Ok(self.vehicles.get(vehicle))
    }

    fn write(&mut self, frame: &Frame, result: &FrameResult) -> Result<(), RecordError> {
        let Some(channels) = self.channels(&result.vehicle)? else {
            self.summary.unrecorded += 1;
            return Ok(());
        };
        let (image, overlay, costmap, figures) = (
            channels.image,
            channels.overlay,
            channels.costmap,
            channels.figures,
        );
        let time_ns = if frame.timestamp_ns > 0 {
            frame.timestamp_ns
        } else {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64)
        };
        let camera_frame = format!("{}/camera", result.vehicle);
        let mut messages: Vec<(u16, Value)> = Vec::with_capacity(4);
        // The pipeline decoded this image already, so decoding cannot fail here but for a
        // processor that did not (a test's fake); the figures are recorded anyway.
        let opts = self.options;
        if let Ok(drawn) = render::overlay(frame, &result.mask, opts.jpeg_quality, opts.max_pixels)
        {
            let (format, bytes) = match render::left_image(frame) {
                ImageData::Png { data } => ("png", data.clone()),
                ImageData::Jpeg { data } => ("jpeg", data.clone()),
                _ => (
                    "jpeg",
                    farsight_proto::pixels::encode_rgb_jpeg(
                        drawn.width,
                        drawn.height,
                        &drawn.image_rgb,
                        opts.jpeg_quality,
                    ),
                ),
            };
            messages.push((
                image,
                compressed_image(time_ns, &camera_frame, format, &bytes),
            ));
            messages.push((
                overlay,
                compressed_image(time_ns, &camera_frame, "jpeg", &drawn.jpeg),
            ));
        }
        if let Some(grid) = &result.costmap {
            messages.push((costmap, grid_message(time_ns, grid)));
        }
        let figures_json = serde_json::to_value(Figures::of(result, frame.timestamp_ns))
            .expect("figures are JSON");
        messages.push((figures, figures_json));
        for (channel_id, message) in messages {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: result.seq as u32,
                log_time: time_ns,
                publish_time: time_ns,
            };
            self.mcap
                .write_to_known_channel(&header, message.to_string().as_bytes())
                .map_err(|e| self.fail(e))?;
            self.summary.messages += 1;
        }
        // The frame's chunk ends here, so the file always ends with a whole frame.
        self.mcap.flush().map_err(|e| self.fail(e))?;
        self.whole = self.position.load(Ordering::Relaxed);
        self.summary.frames += 1;
        Ok(())
    }
}

fn timestamp(time_ns: u64) -> Value {
    json!({ "sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000 })
}

/// A `foxglove.CompressedImage` message.
fn compressed_image(time_ns: u64, frame_id: &str, format: &str, bytes: &[u8]) -> Value {
    json!({
        "timestamp": timestamp(time_ns),
        "frame_id": frame_id,
        "format": format,
        "data": BASE64.encode(bytes),
    })
}

/// Foxglove's `NumericType` of an `int8` field.
const NUMERIC_INT8: u8 = 2;

/// A `foxglove.Grid` message of the cost grid: cells along x in a row, rows along y,
/// the grid's corner at `(origin_x_m, origin_y_m)` of the ground frame.
fn grid_message(time_ns: u64, grid: &Costmap) -> Value {
    let cells: Vec<u8> = grid.data.iter().map(|&c| c as u8).collect();
    json!({
        "timestamp": timestamp(time_ns),
        "frame_id": grid.frame_id,
        "pose": {
            "position": { "x": grid.origin_x_m, "y": grid.origin_y_m, "z": 0.0 },
            "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
        },
        "column_count": grid.width,
        "cell_size": { "x": grid.resolution_m, "y": grid.resolution_m },
        "row_stride": grid.width,
        "cell_stride": 1,
        "fields": [{ "name": "cost", "offset": 0, "type": NUMERIC_INT8 }],
        "data": BASE64.encode(cells),
    })
}

fn time_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 },
        },
    })
}

fn base64_schema() -> Value {
    json!({ "type": "string", "contentEncoding": "base64" })
}

/// The JSON Schema of `foxglove.CompressedImage` (its fields as Foxglove defines them).
fn compressed_image_schema() -> Value {
    json!({
        "title": "foxglove.CompressedImage",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": { "type": "string" },
            "data": base64_schema(),
            "format": { "type": "string", "description": "jpeg or png" },
        },
    })
}

/// The JSON Schema of `foxglove.Grid` (its fields as Foxglove defines them).
fn grid_schema() -> Value {
    let vector = |axes: &[&str]| {
        let properties: serde_json::Map<String, Value> = axes
            .iter()
            .map(|a| ((*a).to_owned(), json!({ "type": "number" })))
            .collect();
        json!({ "type": "object", "properties": properties })
    };
    json!({
        "title": "foxglove.Grid",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": { "type": "string" },
            "pose": {
                "type": "object",
                "properties": {
                    "position": vector(&["x", "y", "z"]),
                    "orientation": vector(&["x", "y", "z", "w"]),
                },
            },
            "column_count": { "type": "integer", "minimum": 0 },
            "cell_size": vector(&["x", "y"]),
            "row_stride": { "type": "integer", "minimum": 0 },
            "cell_stride": { "type": "integer", "minimum": 0 },
            "fields": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": { "type": "string" },
                        "offset": { "type": "integer", "minimum": 0 },
                        "type": { "type": "integer", "minimum": 0, "maximum": 8 },
                    },
                },
            },
            "data": base64_schema(),
        },
    })
}
