//! Optional bearer-token authentication.
//!
//! Tokens are compared with `subtle`'s constant-time equality, and every configured token
//! is compared (no early exit), so the time taken says nothing about how much of a token
//! matched; only the length of a wrong guess can show.

use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::Response;
use subtle::ConstantTimeEq;

use super::error::{ApiError, ErrorCode};

/// The accepted tokens; empty means authentication is off.
#[derive(Clone, Default)]
pub struct Tokens(std::sync::Arc<Vec<String>>);

impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tokens({} configured)", self.0.len())
    }
}

impl Tokens {
    /// Accepts any of `tokens`; none means every request is accepted.
    pub fn new(tokens: Vec<String>) -> Self {
        Tokens(std::sync::Arc::new(tokens))
    }

    /// Whether an `Authorization` header value is accepted.
    pub fn accepts(&self, authorization: Option<&str>) -> bool {
        if self.0.is_empty() {
            return true;
        }
        // RFC 7235: the scheme name is case-insensitive.
        let Some(given) = authorization
            .and_then(|h| h.split_once(' '))
            .and_then(|(scheme, token)| scheme.eq_ignore_ascii_case("bearer").then_some(token))
        else {
            return false;
        };
        let given = given.trim().as_bytes();
        self.0
            .iter()
            .fold(subtle::Choice::from(0), |any, token| {
                any | token.as_bytes().ct_eq(given)
            })
            .into()
    }
}

/// Middleware: 401 with a JSON error unless the request carries an accepted token.
pub async fn require_token(
    State(tokens): State<Tokens>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let header = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    if tokens.accepts(header) {
        Ok(next.run(request).await)
    } else {
        Err(ApiError::new(
            ErrorCode::Unauthorized,
            "missing or invalid bearer token",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_checked_only_when_configured() {
        assert!(Tokens::default().accepts(None));
        let tokens = Tokens::new(vec!["alpha".into(), "beta".into()]);
        for (header, ok) in [
            (Some("Bearer alpha"), true),
            (Some("Bearer beta"), true),
            (Some("bearer alpha"), true),
            (Some("BEARER beta"), true),
            (Some("Bearerx alpha"), false),
            (Some("Bearer alph"), false),
            (Some("Bearer alphaa"), false),
            (Some("alpha"), false),
            (Some("Basic alpha"), false),
            (None, false),
        ] {
            assert_eq!(tokens.accepts(header), ok, "{header:?}");
        }
    }
}
