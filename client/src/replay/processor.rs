//! What turns a frame into a result: the service, in-process or over the network.

use std::error::Error;

use farsight_proto::{Frame, FrameResult, Params};

/// Why a frame produced no result.
#[derive(Debug, thiserror::Error)]
#[error("{processor}: {source}")]
pub struct ProcessError {
    /// The processor that failed, as [`FrameProcessor::describe`] names it.
    pub processor: String,
    /// The cause.
    #[source]
    pub source: Box<dyn Error + Send + Sync + 'static>,
}

impl ProcessError {
    /// Whether the frame was lost on the way (a stream that may lose frames, such as ROS
    /// 2 topics, gave no answer: [`crate::zenoh::ZenohError::Lost`]) rather than failed.
    pub fn is_lost(&self) -> bool {
        matches!(
            self.source.downcast_ref::<crate::zenoh::ZenohError>(),
            Some(crate::zenoh::ZenohError::Lost { .. })
        )
    }
}

/// Runs one learning cycle per frame: the embedded pipeline, or a client of a running
/// service (HTTP or Zenoh) implementing the same trait.
///
/// A replay with `--concurrency N` runs N lanes, each on its own thread with its own
/// processor: the one given and `N - 1` [`fork`](FrameProcessor::fork)s of it.
pub trait FrameProcessor: Send {
    /// A short description for reports, e.g. `embedded pipeline` or a server address.
    fn describe(&self) -> String;
    /// Processes `frame` with `params` (the frame's own overrides apply on top).
    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError>;
    /// Another processor for a concurrent lane: the same target, scratch state of its
    /// own, and whatever it records (latencies, pacing) shared with `self`.
    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError>;
}

/// The farsight pipeline run in-process, with its scratch buffers kept across frames and
/// a model memory of its own (as the service's: per vehicle, default limits).
#[cfg(feature = "embedded")]
pub struct EmbeddedProcessor {
    pipeline: farsight_core::pipeline::Pipeline,
    memory: std::sync::Arc<farsight_core::model_bank::ModelBank>,
}

#[cfg(feature = "embedded")]
impl EmbeddedProcessor {
    /// A processor with a fresh pipeline and an empty model memory.
    pub fn new() -> Self {
        EmbeddedProcessor {
            pipeline: farsight_core::pipeline::Pipeline::new(),
            memory: std::sync::Arc::default(),
        }
    }
}

#[cfg(feature = "embedded")]
impl Default for EmbeddedProcessor {
    fn default() -> Self {
        EmbeddedProcessor::new()
    }
}

#[cfg(feature = "embedded")]
impl FrameProcessor for EmbeddedProcessor {
    fn describe(&self) -> String {
        "embedded pipeline".into()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        farsight_core::model_bank::run_remembering(
            &mut self.pipeline,
            &self.memory,
            frame,
            params,
            &|| false,
        )
        .map_err(|e| ProcessError {
            processor: self.describe(),
            source: Box::new(e),
        })
    }

    /// A fresh pipeline sharing the model memory, as the service's workers do (with
    /// several lanes, past models of a vehicle enter the memory in the order its frames
    /// finish, which can differ from run to run).
    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(EmbeddedProcessor {
            pipeline: farsight_core::pipeline::Pipeline::new(),
            memory: std::sync::Arc::clone(&self.memory),
        }))
    }
}
