//! `farsight-replay ... --record FILE.mcap`: a [`FrameProcessor`] that hands every
//! result, with its frame, to an MCAP recording (`farsight_record`, the same
//! writer and channels as `farsight-server serve --record`).

use std::ops::DerefMut;
use std::sync::Arc;

use farsight_proto::{Frame, FrameResult, Params};
use farsight_record::RecordHandle;

use super::{FrameProcessor, ProcessError};

/// Wraps a processor (`&mut dyn FrameProcessor` or a boxed fork) and records each
/// result it returns; its forks record to the same file.
pub struct RecordingProcessor<P> {
    inner: P,
    handle: RecordHandle,
}

impl<P> RecordingProcessor<P> {
    /// Records `inner`'s results through `handle`.
    pub fn new(inner: P, handle: RecordHandle) -> Self {
        RecordingProcessor { inner, handle }
    }
}

impl<P> FrameProcessor for RecordingProcessor<P>
where
    P: DerefMut<Target = dyn FrameProcessor> + Send,
{
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn process(&mut self, frame: &Frame, params: &Params) -> Result<FrameResult, ProcessError> {
        let result = self.inner.process(frame, params)?;
        self.handle.record(Arc::new(frame.clone()), result.clone());
        Ok(result)
    }

    fn fork(&self) -> Result<Box<dyn FrameProcessor>, ProcessError> {
        Ok(Box::new(RecordingProcessor {
            inner: self.inner.fork()?,
            handle: self.handle.clone(),
        }))
    }
}
