//! [`HttpClient`]: frames to a farsight server over HTTP, as CBOR.
//!
//! ```no_run
//! # async fn demo(frame: farsight_proto::Frame) -> Result<(), farsight_client::http::HttpError> {
//! use std::time::Duration;
//! use farsight_client::http::HttpClient;
//!
//! let client = HttpClient::new("http://127.0.0.1:8080")?
//!     .with_timeout(Duration::from_secs(10))
//!     .with_retries(3);
//! let result = client.process(&frame).await?;
//! println!("{} support vectors", result.support_vectors);
//! # Ok(()) }
//! ```

use std::time::Duration;

use farsight_proto::{ErrorBody, Frame, FrameResult, Params};
use reqwest::StatusCode;
use reqwest::header::{ACCEPT, CONTENT_TYPE, RETRY_AFTER};

const CBOR: &str = "application/cbor";

/// Why a request failed.
#[derive(Debug, thiserror::Error)]
pub enum HttpError {
    /// The base URL does not parse.
    #[error("bad server URL `{0}`")]
    BadUrl(String),
    /// Connecting, sending or receiving failed.
    #[error("HTTP transport: {0}")]
    Transport(#[source] reqwest::Error),
    /// No answer within the client's timeout.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
    /// The server refused the request with a JSON error body.
    #[error("server answered {status}: {code}: {message}")]
    Api {
        /// HTTP status.
        status: u16,
        /// The error body's `code`, e.g. `payload_too_large`.
        code: String,
        /// The error body's `message`.
        message: String,
    },
    /// The server stayed overloaded (503) through every retry.
    #[error("server overloaded after {attempts} attempts")]
    Overloaded {
        /// Requests sent.
        attempts: u32,
    },
    /// A success body that does not decode.
    #[error("undecodable answer: {0}")]
    Decode(String),
}

impl HttpError {
    /// The error body's code, for [`HttpError::Api`].
    pub fn code(&self) -> Option<&str> {
        match self {
            HttpError::Api { code, .. } => Some(code),
            _ => None,
        }
    }
}

/// An async client of one farsight server.
#[derive(Debug, Clone)]
pub struct HttpClient {
    base: String,
    http: reqwest::Client,
    token: Option<String>,
    timeout: Duration,
    retries: u32,
    max_retry_delay: Duration,
}

impl HttpClient {
    /// A client of `base_url` (e.g. `http://127.0.0.1:8080`), with a 30 s timeout and 3
    /// retries on 503.
    pub fn new(base_url: &str) -> Result<Self, HttpError> {
        let base = base_url.trim_end_matches('/').to_owned();
        reqwest::Url::parse(&base).map_err(|_| HttpError::BadUrl(base_url.to_owned()))?;
        Ok(HttpClient {
            base,
            http: reqwest::Client::new(),
            token: None,
            timeout: Duration::from_secs(30),
            retries: 3,
            max_retry_delay: Duration::from_secs(1),
        })
    }

    /// Sends `Authorization: Bearer token`.
    pub fn with_token(mut self, token: impl Into<String>) -> Self {
        self.token = Some(token.into());
        self
    }

    /// Time limit of each attempt.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// Retries after a 503 (0 = none).
    pub fn with_retries(mut self, retries: u32) -> Self {
        self.retries = retries;
        self
    }

    /// Longest wait between retries, whatever `Retry-After` says (default 1 s).
    pub fn with_max_retry_delay(mut self, delay: Duration) -> Self {
        self.max_retry_delay = delay;
        self
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let builder = self
            .http
            .request(method, format!("{}{path}", self.base))
            .timeout(self.timeout);
        match &self.token {
            Some(token) => builder.bearer_auth(token),
            None => builder,
        }
    }

    fn transport(&self, e: reqwest::Error) -> HttpError {
        if e.is_timeout() {
            HttpError::Timeout(self.timeout)
        } else {
            HttpError::Transport(e)
        }
    }

    async fn api_error(&self, response: reqwest::Response) -> HttpError {
        let status = response.status().as_u16();
        match response.bytes().await {
            Ok(body) => match serde_json::from_slice::<ErrorBody>(&body) {
                Ok(body) => HttpError::Api {
                    status,
                    code: body.error.code,
                    message: body.error.message,
                },
                Err(_) => HttpError::Api {
                    status,
                    code: "unknown".into(),
                    message: String::from_utf8_lossy(&body).into_owned(),
                },
            },
            Err(e) => self.transport(e),
        }
    }

    /// Runs one frame on the server (CBOR both ways), retrying on 503.
    pub async fn process(&self, frame: &Frame) -> Result<FrameResult, HttpError> {
        let mut body = Vec::new();
        ciborium::into_writer(frame, &mut body).map_err(|e| HttpError::Decode(e.to_string()))?;
        let mut attempts = 0;
        loop {
            attempts += 1;
            let response = self
                .request(reqwest::Method::POST, "/v1/frames")
                .header(CONTENT_TYPE, CBOR)
                .header(ACCEPT, CBOR)
                .body(body.clone())
                .send()
                .await
                .map_err(|e| self.transport(e))?;
            match response.status() {
                StatusCode::OK => {
                    let bytes = response.bytes().await.map_err(|e| self.transport(e))?;
                    return ciborium::from_reader(bytes.as_ref())
                        .map_err(|e| HttpError::Decode(e.to_string()));
                }
                StatusCode::SERVICE_UNAVAILABLE if attempts <= self.retries => {
                    let after = response
                        .headers()
                        .get(RETRY_AFTER)
                        .and_then(|v| v.to_str().ok())
                        .and_then(|v| v.parse::<u64>().ok())
                        .map_or(self.max_retry_delay, Duration::from_secs);
                    tokio::time::sleep(after.min(self.max_retry_delay)).await;
                }
                StatusCode::SERVICE_UNAVAILABLE => return Err(HttpError::Overloaded { attempts }),
                _ => return Err(self.api_error(response).await),
            }
        }
    }

    /// The server's base parameters (`GET /v1/params`).
    pub async fn params(&self) -> Result<Params, HttpError> {
        let response = self
            .request(reqwest::Method::GET, "/v1/params")
            .send()
            .await
            .map_err(|e| self.transport(e))?;
        if response.status() != StatusCode::OK {
            return Err(self.api_error(response).await);
        }
        let bytes = response.bytes().await.map_err(|e| self.transport(e))?;
        serde_json::from_slice(&bytes).map_err(|e| HttpError::Decode(e.to_string()))
    }

    /// Whether the server accepts frames now (`GET /readyz` answers 200).
    pub async fn ready(&self) -> Result<bool, HttpError> {
        let response = self
            .request(reqwest::Method::GET, "/readyz")
            .send()
            .await
            .map_err(|e| self.transport(e))?;
        Ok(response.status() == StatusCode::OK)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_checked_and_trimmed() {
        assert!(matches!(
            HttpClient::new("not a url"),
            Err(HttpError::BadUrl(_))
        ));
        let client = HttpClient::new("http://127.0.0.1:8080/").unwrap();
        assert_eq!(client.base, "http://127.0.0.1:8080");
    }
}
