//! What happens when a frame is done, for every transport: HTTP and Zenoh queries (whose
//! sender waits for the answer), Zenoh pub/sub and ROS 2 (whose results are published).
//! One place to read it:
//!
//! 1. The workers have shown the frame and its result to the pool's taps, the live
//!    viewer and the recording, on the worker thread, before answering
//!    ([`Tap`](super::workers::Tap)); nothing here waits for them.
//! 2. [`finish`] counts the frame in the metrics (`farsight_frames_total`, the queue
//!    wait and the stage timings), hands the result to its [`Recipient`] — back to the
//!    sender, or published on the transport's keys or topics — and counts the
//!    request's latency once the recipient says the answer is out ([`Latency`]).
//! 3. A frame that failed is counted in `farsight_errors_total`; its error goes back to
//!    a sender that waits for one, or, when nobody does (pub/sub, ROS 2), to the log
//!    (`frame failed`). Frames refused before they reached a worker take the same
//!    counter and log line through [`unanswered`].
//!
//! A pub/sub frame replaced by a newer one of its vehicle (latest wins) has no outcome
//! and no metrics of its own here: the pool counted it as dropped ([`finish_latest`]).

use std::future::Future;
use std::time::Instant;

use farsight_proto::FrameResult;
use tokio::sync::oneshot;

use super::error::{ApiError, ErrorCode};
use super::metrics::{Metrics, Transport};
use super::workers::{Outcome, ProcessError, Processed};

/// Where a finished frame's result goes.
pub trait Recipient {
    /// What the front end gets back once the result is delivered.
    type Answer;

    /// The key (vehicle) a failure is logged under when nobody waits for an answer; `None`
    /// when the error goes back to the sender, who then learns why.
    fn unanswered_key(&self) -> Option<&str>;

    /// Delivers `result`, and calls [`Latency::delivered`] when the answer is out (not
    /// at all when it could not be delivered; the recipient logs why).
    fn deliver(
        self,
        result: FrameResult,
        latency: Latency<'_>,
    ) -> impl Future<Output = Self::Answer> + Send;
}

/// The request's latency, counted (`farsight_request_duration_seconds`) when the answer is out.
#[derive(Debug)]
#[must_use = "call `delivered` once the answer is out"]
pub struct Latency<'a> {
    metrics: &'a Metrics,
    transport: Transport,
    arrived: Instant,
}

impl Latency<'_> {
    /// The answer is out: counts the time since the frame arrived.
    pub fn delivered(self) {
        self.metrics
            .request_seconds(self.transport, self.arrived.elapsed().as_secs_f64());
    }
}

/// Request/reply (HTTP, Zenoh queries): the result goes back to the caller, which
/// encodes and sends it; its latency ends here, before the encoding.
#[derive(Debug, Clone, Copy)]
pub struct Caller;

impl Recipient for Caller {
    type Answer = FrameResult;

    fn unanswered_key(&self) -> Option<&str> {
        None
    }

    async fn deliver(self, result: FrameResult, latency: Latency<'_>) -> FrameResult {
        latency.delivered();
        result
    }
}

/// The one path of a finished frame of `transport` that arrived at `arrived`: counts
/// `outcome` (the worker's answer, or why there is none) and delivers a result to
/// `recipient`. A failure comes back as `Err`, already counted (and logged when nobody
/// waits for it).
pub async fn finish<R: Recipient>(
    metrics: &Metrics,
    transport: Transport,
    arrived: Instant,
    outcome: Result<Processed, ApiError>,
    recipient: R,
) -> Result<R::Answer, ApiError> {
    match outcome {
        Ok(Processed {
            result,
            queue_seconds,
        }) => {
            metrics.frame_done(transport, &result, queue_seconds);
            let latency = Latency {
                metrics,
                transport,
                arrived,
            };
            Ok(recipient.deliver(result, latency).await)
        }
        Err(e) => {
            match recipient.unanswered_key() {
                Some(key) => unanswered(metrics, transport, key, "frame failed", &e),
                None => metrics.error(transport, e.code),
            }
            Err(e)
        }
    }
}

/// [`finish`] for a latest-wins frame (Zenoh pub/sub, ROS 2): waits for the worker's
/// answer on `receiver`; a closed channel means a newer frame of the vehicle replaced
/// this one, and there is nothing to do.
pub async fn finish_latest<R: Recipient>(
    metrics: &Metrics,
    transport: Transport,
    arrived: Instant,
    receiver: oneshot::Receiver<Outcome>,
    recipient: R,
) {
    let Ok(outcome) = receiver.await else { return };
    // A failure is counted and logged inside: nobody else is told.
    let _ = finish(
        metrics,
        transport,
        arrived,
        outcome.map_err(processing_error),
        recipient,
    )
    .await;
}

/// Counts `error` of `transport` in the metrics and logs it with `what` happened and
/// `key` (a key expression or vehicle): for frames nobody waits an answer for.
pub fn unanswered(
    metrics: &Metrics,
    transport: Transport,
    key: &str,
    what: &str,
    error: &ApiError,
) {
    metrics.error(transport, error.code);
    tracing::warn!(key, code = error.code.as_str(), "{what}: {}", error.message);
}

/// A worker's failure as an API error (a panic is a 500 that names no internals).
pub fn processing_error(error: ProcessError) -> ApiError {
    match error {
        ProcessError::Frame(e) => ApiError::from(e),
        ProcessError::Panicked(message) => {
            tracing::error!("panic while processing a frame: {message}");
            ApiError::new(
                ErrorCode::Internal,
                "internal error while processing the frame",
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;
    use crate::service::workers::tests::{echo, tiny_frame};
    use farsight_core::pipeline::FrameError;

    /// A published recipient that records what it got, and says so only when `deliver`.
    struct Published<'a> {
        got: &'a Mutex<Vec<u64>>,
        out: bool,
    }

    impl Recipient for Published<'_> {
        type Answer = ();

        fn unanswered_key(&self) -> Option<&str> {
            Some("ugv1")
        }

        async fn deliver(self, result: FrameResult, latency: Latency<'_>) {
            self.got.lock().unwrap().push(result.seq);
            if self.out {
                latency.delivered();
            }
        }
    }

    fn processed(seq: u64) -> Result<Processed, ApiError> {
        Ok(Processed {
            result: echo(&tiny_frame("ugv1", seq)),
            queue_seconds: 0.0,
        })
    }

    fn line<'a>(text: &'a str, prefix: &str) -> &'a str {
        text.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` in {text}"))
    }

    #[tokio::test]
    async fn a_result_is_counted_delivered_and_timed_once_out() {
        let metrics = Metrics::default();
        let now = Instant::now();
        let answer = finish(&metrics, Transport::Http, now, processed(3), Caller).await;
        assert_eq!(answer.unwrap().seq, 3);
        let got = Mutex::new(Vec::new());
        let out = Published {
            got: &got,
            out: true,
        };
        finish(&metrics, Transport::ZenohPubSub, now, processed(4), out)
            .await
            .unwrap();
        let lost = Published {
            got: &got,
            out: false,
        };
        finish(&metrics, Transport::ZenohPubSub, now, processed(5), lost)
            .await
            .unwrap();
        assert_eq!(*got.lock().unwrap(), [4, 5]);
        let text = metrics.render(0, 0, 1);
        assert!(
            line(&text, "farsight_frames_total{transport=\"http\"}").ends_with(" 1"),
            "{text}"
        );
        assert!(
            line(&text, "farsight_frames_total{transport=\"zenoh_pubsub\"}").ends_with(" 2"),
            "{text}"
        );
        // Only the delivered answers are timed.
        assert!(
            line(
                &text,
                "farsight_request_duration_seconds_count{transport=\"http\"}"
            )
            .ends_with(" 1"),
            "{text}"
        );
        assert!(
            line(
                &text,
                "farsight_request_duration_seconds_count{transport=\"zenoh_pubsub\"}"
            )
            .ends_with(" 1"),
            "{text}"
        );
    }

    #[tokio::test]
    async fn a_failure_is_counted_and_goes_back_or_to_the_log() {
        let metrics = Metrics::default();
        let now = Instant::now();
        let bad = || Err(ApiError::new(ErrorCode::Unprocessable, "bad"));
        let to_caller = finish(&metrics, Transport::ZenohQuery, now, bad(), Caller).await;
        assert_eq!(to_caller.unwrap_err().code, ErrorCode::Unprocessable);
        let got = Mutex::new(Vec::new());
        let published = Published {
            got: &got,
            out: true,
        };
        let logged = finish(&metrics, Transport::Ros2, now, bad(), published).await;
        assert!(logged.is_err() && got.lock().unwrap().is_empty());
        let text = metrics.render(0, 0, 1);
        for transport in ["zenoh_query", "ros2"] {
            let errors = text
                .lines()
                .find(|l| {
                    l.starts_with("farsight_errors_total")
                        && l.contains(&format!("transport=\"{transport}\""))
                        && l.contains("unprocessable")
                })
                .unwrap_or_else(|| panic!("{transport}: {text}"));
            assert!(errors.ends_with(" 1"), "{errors}");
        }
        assert!(!text.contains("farsight_frames_total{transport=\"ros2\"} 1"));
    }

    #[tokio::test]
    async fn a_replaced_frame_has_no_outcome_and_a_failed_one_is_counted() {
        let metrics = Metrics::default();
        let got = Mutex::new(Vec::new());
        let (reply, replaced) = oneshot::channel::<Outcome>();
        drop(reply);
        let recipient = Published {
            got: &got,
            out: true,
        };
        finish_latest(
            &metrics,
            Transport::Ros2,
            Instant::now(),
            replaced,
            recipient,
        )
        .await;
        let (reply, failed) = oneshot::channel::<Outcome>();
        reply
            .send(Err(ProcessError::Frame(FrameError::Abandoned {
                stage: "svm",
            })))
            .unwrap();
        let recipient = Published {
            got: &got,
            out: true,
        };
        finish_latest(&metrics, Transport::Ros2, Instant::now(), failed, recipient).await;
        assert!(got.lock().unwrap().is_empty());
        let text = metrics.render(0, 0, 1);
        let errors: Vec<&str> = text
            .lines()
            .filter(|l| {
                l.starts_with("farsight_errors_total")
                    && l.contains("transport=\"ros2\"")
                    && !l.ends_with(" 0")
            })
            .collect();
        assert_eq!(errors.len(), 1, "only the failed frame: {errors:?}");
    }
}
