//! `GET /`: the live page, one HTML file with its CSS and JavaScript inline
//! (`page.html`, compiled into the binary; no framework, nothing fetched from elsewhere).
//!
//! The page itself holds no data, so it is served without a token; everything it shows
//! comes from `/v1/viewer/*`, which needs one when tokens are configured. The page takes
//! the token from the URL fragment (`/#token=TOKEN`, which browsers never send to the
//! server) or from its login form, keeps it in the tab's session storage, and sends it
//! as `Authorization: Bearer`. Other fragment keys: `vehicle=V` (watch `V` first) and
//! `updates=N` (close the stream after N updates: a still picture for headless
//! snapshots).

use axum::http::header;
use axum::response::IntoResponse;

/// The page.
pub const PAGE: &str = include_str!("page.html");

/// `GET /`.
pub async fn page() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::REFERRER_POLICY, "no-referrer"),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; \
                 img-src data:; connect-src 'self'; form-action 'none'; frame-ancestors 'none'",
            ),
        ],
        PAGE,
    )
}
