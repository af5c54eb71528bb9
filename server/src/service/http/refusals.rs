//! The JSON error body for the requests hyper refuses itself, before the router sees
//! them (issue 24, item 5).
//!
//! hyper answers a request head it cannot parse with a canned response of its own: an
//! empty body and 400 (a bad request line or header, two different `Content-Length`s),
//! 414 (a URL over 64 kB) or 431 (more than 100 headers, a head over hyper's buffer, and
//! also a `Content-Length` over `u64::MAX - 2`). No tower layer sees those, so
//! [`RefusalBodies`] wraps the connection's socket and replaces that canned response, as
//! it is written, with the documented `{"error": {"code", "message"}}` body:
//! `undecodable` (400), `uri_too_long` (414), `headers_too_large` (431) and, when the head
//! read declared a body longer than any (a `Content-Length` hyper cannot represent),
//! `payload_too_large` (413). Each is counted in `farsight_errors_total{transport="http"}`.
//!
//! A write is taken for hyper's canned response only when it is a whole response head
//! with `content-length: 0` and no `content-type`: every response of the router carries a
//! `content-type`, and no body farsight sends (JSON, CBOR, PNG, JPEG, HTML, Server-Sent
//! Events) can begin with `HTTP/1.1`.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll, ready};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use crate::service::error::{ApiError, ErrorCode};
use crate::service::metrics::{Metrics, Transport};

/// A connection's socket whose canned hyper refusals get the JSON error body.
#[derive(Debug)]
pub struct RefusalBodies<IO> {
    inner: IO,
    metrics: Arc<Metrics>,
    lengths: LengthScan,
    /// The response standing in for a canned one, while it is written.
    replacing: Option<Replacing>,
}

/// A replacement response being written.
#[derive(Debug)]
struct Replacing {
    bytes: Vec<u8>,
    written: usize,
    /// The length of the canned response it replaces (what the writer is told).
    stands_for: usize,
}

impl<IO> RefusalBodies<IO> {
    /// Wraps `inner`, counting the refusals in `metrics`.
    pub fn new(inner: IO, metrics: Arc<Metrics>) -> Self {
        RefusalBodies {
            inner,
            metrics,
            lengths: LengthScan::default(),
            replacing: None,
        }
    }

    /// The replacement of a canned response `head`, if it is one.
    fn replacement(&self, head: &[u8]) -> Option<Replacing> {
        let status = canned_status(head)?;
        let error = match status {
            400 => ApiError::new(
                ErrorCode::Undecodable,
                "the request head is malformed (a bad request line or header, or \
                 Content-Length headers that disagree)",
            ),
            414 => ApiError::new(ErrorCode::UriTooLong, "the URL is over 65534 bytes"),
            431 if self.lengths.huge => ApiError::new(
                ErrorCode::PayloadTooLarge,
                "Content-Length declares a body longer than any this server reads",
            ),
            431 => ApiError::new(
                ErrorCode::HeadersTooLarge,
                "the request head has more than 100 headers or is over 400 kB",
            ),
            _ => return None,
        };
        self.metrics.error(Transport::Http, error.code);
        Some(Replacing {
            bytes: response(&error),
            written: 0,
            stands_for: head.len(),
        })
    }
}

/// The status of `head` if it is hyper's canned refusal: a whole response head, status
/// 4xx, `content-length: 0`, no `content-type`.
fn canned_status(head: &[u8]) -> Option<u16> {
    const MAX_CANNED: usize = 512;
    if head.len() > MAX_CANNED || !head.starts_with(b"HTTP/1.1 4") || !head.ends_with(b"\r\n\r\n") {
        return None;
    }
    let text = std::str::from_utf8(head).ok()?.to_ascii_lowercase();
    if !text.contains("\r\ncontent-length: 0\r\n") || text.contains("\r\ncontent-type:") {
        return None;
    }
    text.get(9..12)?.parse().ok()
}

/// A whole HTTP/1.1 response of `error`, closing the connection.
fn response(error: &ApiError) -> Vec<u8> {
    let body = serde_json::to_vec(&error.body()).expect("JSON encoding to memory cannot fail");
    let status = error.code.status();
    let mut bytes = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
         connection: close\r\n\r\n",
        status.as_u16(),
        status.canonical_reason().unwrap_or(""),
        body.len()
    )
    .into_bytes();
    bytes.extend_from_slice(&body);
    bytes
}

/// Watches the bytes read for a `Content-Length` line whose value hyper cannot represent
/// (over `u64::MAX - 2`), carrying a line's start across reads.
#[derive(Debug, Default)]
struct LengthScan {
    /// The start of the line the last read ended in (at most [`LengthScan::KEEP`] bytes).
    carry: Vec<u8>,
    huge: bool,
}

impl LengthScan {
    /// Bytes of a line kept: the header name and more digits than any `u64` has.
    const KEEP: usize = 64;

    fn feed(&mut self, mut bytes: &[u8]) {
        while let Some(end) = bytes.iter().position(|&b| b == b'\n') {
            let (line, rest) = (&bytes[..end], &bytes[end + 1..]);
            if self.carry.is_empty() {
                self.check(line);
            } else {
                self.keep(line);
                let carried = std::mem::take(&mut self.carry);
                self.check(&carried);
            }
            bytes = rest;
        }
        self.keep(bytes);
    }

    fn keep(&mut self, bytes: &[u8]) {
        let room = Self::KEEP.saturating_sub(self.carry.len());
        self.carry
            .extend_from_slice(&bytes[..bytes.len().min(room)]);
    }

    fn check(&mut self, line: &[u8]) {
        const NAME: &[u8] = b"content-length:";
        if line.len() < NAME.len() || !line[..NAME.len()].eq_ignore_ascii_case(NAME) {
            return;
        }
        let value = line[NAME.len()..].trim_ascii();
        if value.is_empty() || !value.iter().all(u8::is_ascii_digit) {
            return;
        }
        let representable = std::str::from_utf8(value)
            .ok()
            .and_then(|digits| digits.parse::<u64>().ok())
            .is_some_and(|n| n <= u64::MAX - 2);
        self.huge |= !representable;
    }
}

impl<IO: AsyncRead + Unpin> AsyncRead for RefusalBodies<IO> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        ready!(Pin::new(&mut this.inner).poll_read(cx, buf))?;
        this.lengths.feed(&buf.filled()[before..]);
        Poll::Ready(Ok(()))
    }
}

impl<IO: AsyncWrite + Unpin> RefusalBodies<IO> {
    /// Writes the replacement under way; then tells the writer its canned response went.
    fn poll_replace(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<usize>> {
        let replacing = self.replacing.as_mut().expect("called while replacing");
        while replacing.written < replacing.bytes.len() {
            let rest = &replacing.bytes[replacing.written..];
            let n = ready!(Pin::new(&mut self.inner).poll_write(cx, rest))?;
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            replacing.written += n;
        }
        let stands_for = replacing.stands_for;
        self.replacing = None;
        Poll::Ready(Ok(stands_for))
    }
}

impl<IO: AsyncWrite + Unpin> AsyncWrite for RefusalBodies<IO> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.replacing.is_none() {
            match this.replacement(buf) {
                Some(replacing) => this.replacing = Some(replacing),
                None => return Pin::new(&mut this.inner).poll_write(cx, buf),
            }
        }
        this.poll_replace(cx)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.replacing.is_none() {
            // hyper writes its canned head as one slice, with no body.
            let mut full = bufs.iter().filter(|b| !b.is_empty());
            let replacing = match (full.next(), full.next()) {
                (Some(head), None) => this.replacement(head),
                _ => None,
            };
            match replacing {
                Some(replacing) => this.replacing = Some(replacing),
                None => return Pin::new(&mut this.inner).poll_write_vectored(cx, bufs),
            }
        }
        this.poll_replace(cx)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_hyper_s_canned_heads_are_taken() {
        let canned = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\n\
                       date: Mon, 21 Dec 2026 22:00:00 GMT\r\n\r\n";
        assert_eq!(canned_status(canned), Some(431));
        let routed = b"HTTP/1.1 404 Not Found\r\ncontent-type: application/json\r\n\
                       content-length: 0\r\n\r\n";
        assert_eq!(canned_status(routed), None);
        assert_eq!(canned_status(b"{\"error\":{}}"), None);
    }

    #[test]
    fn a_content_length_over_u64_max_minus_2_is_seen_across_reads() {
        let check = |reads: &[&[u8]]| {
            let mut scan = LengthScan::default();
            reads.iter().for_each(|r| scan.feed(r));
            scan.huge
        };
        let head: &[u8] = b"POST / HTTP/1.1\r\nContent-Length: 18446744073709551615\r\n\r\n";
        assert!(check(&[head]));
        assert!(check(&[&head[..30], &head[30..40], &head[40..]]));
        assert!(check(&[
            b"x\r\ncontent-length:  99999999999999999999999999999\r\n"
        ]));
        assert!(!check(&[
            b"POST / HTTP/1.1\r\nContent-Length: 18446744073709551613\r\n"
        ]));
        assert!(!check(&[
            b"POST / HTTP/1.1\r\nX-Content-Length: 99999999999999999999\r\n"
        ]));
    }
}
