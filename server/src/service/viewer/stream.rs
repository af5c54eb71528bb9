//! The viewer's HTTP side: `GET /v1/viewer/vehicles` (the vehicles seen, with their
//! counters) and `GET /v1/viewer/stream?vehicle=V` (Server-Sent Events: one `update`
//! event, JSON, per drawn frame of `V`). Both sit behind the API tokens when tokens are
//! configured; the page sends them in an `Authorization` header, never in the URL.

use std::convert::Infallible;

use axum::Json;
use axum::extract::{Query, RawQuery, State, rejection::QueryRejection};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use serde::Deserialize;

use super::{Streams, VehicleEntry, Watch, WatchRefused};
use crate::service::error::{ApiError, ErrorCode, RETRY_AFTER};

/// The answer of `GET /v1/viewer/vehicles`.
#[derive(Debug, serde::Serialize)]
pub struct VehicleList {
    /// Streams open now.
    pub viewers: usize,
    /// Most streams allowed (`viewer_max`).
    pub viewer_max: usize,
    /// The vehicles seen, by name (at most `MAX_LISTED_VEHICLES`).
    pub vehicles: Vec<VehicleEntry>,
}

/// `GET /v1/viewer/vehicles`.
pub async fn vehicles(State(viewer): State<Streams>) -> Json<VehicleList> {
    Json(VehicleList {
        viewers: viewer.viewers(),
        viewer_max: viewer.config().viewer_max,
        vehicles: viewer.vehicles(),
    })
}

/// The query of `GET /v1/viewer/stream`.
#[derive(Debug, Deserialize)]
pub struct StreamQuery {
    /// The vehicle to watch.
    pub vehicle: String,
}

/// `GET /v1/viewer/stream?vehicle=V`: 422 for a bad or missing vehicle name, 503 at
/// the viewer limit.
pub async fn stream(
    State(viewer): State<Streams>,
    RawQuery(raw): RawQuery,
    query: Result<Query<StreamQuery>, QueryRejection>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    // `Query` decodes percent escapes lossily (`%FF` becomes U+FFFD): refuse them first.
    if let Some(raw) = raw.as_deref() {
        strict_utf8(raw).map_err(|e| ApiError::new(ErrorCode::Unprocessable, e))?;
    }
    let Query(query) = query.map_err(|e| {
        ApiError::new(
            ErrorCode::Unprocessable,
            format!("give ?vehicle=NAME: {}", e.body_text()),
        )
    })?;
    farsight_proto::validate_vehicle(&query.vehicle)
        .map_err(|e| ApiError::new(ErrorCode::Unprocessable, e.to_string()))?;
    let watch = viewer
        .watch(&query.vehicle)
        .map_err(|e @ WatchRefused::Full(_)| ApiError {
            retry_after: Some(RETRY_AFTER),
            ..ApiError::new(ErrorCode::Overloaded, e.to_string())
        })?;
    Ok(Sse::new(updates(watch)).keep_alive(KeepAlive::default()))
}

/// Checks that every percent-decoded key and value of the query `raw` is UTF-8.
fn strict_utf8(raw: &str) -> Result<(), String> {
    for part in raw.split('&') {
        let mut bytes = Vec::with_capacity(part.len());
        let mut rest = part.as_bytes();
        while let Some((&b, tail)) = rest.split_first() {
            let hex = |d: u8| (d as char).to_digit(16);
            match (b, tail) {
                (b'%', [h, l, more @ ..]) if hex(*h).is_some() && hex(*l).is_some() => {
                    bytes.push((hex(*h).unwrap_or(0) * 16 + hex(*l).unwrap_or(0)) as u8);
                    rest = more;
                }
                _ => {
                    bytes.push(b);
                    rest = tail;
                }
            }
        }
        if std::str::from_utf8(&bytes).is_err() {
            return Err(format!(
                "the query part `{part}` is not UTF-8 once percent-decoded"
            ));
        }
    }
    Ok(())
}

/// The stream's events: the latest update each time there is a newer one; it ends when
/// the viewer closes (shutdown). Dropping it closes the [`Watch`].
fn updates(watch: Watch) -> impl Stream<Item = Result<Event, Infallible>> {
    futures_util::stream::unfold(watch, |mut watch| async move {
        loop {
            watch.updates.changed().await.ok()?;
            let latest = watch.updates.borrow_and_update().clone();
            if let Some(update) = latest {
                let event = Event::default().event("update").data(&*update);
                return Some((Ok(event), watch));
            }
        }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn percent_escapes_that_are_not_utf8_are_refused() {
        assert!(super::strict_utf8("vehicle=%FF%FE").is_err());
        assert!(super::strict_utf8("vehicle=ugv%C3%A9&x=%zz%").is_ok());
        assert!(super::strict_utf8("vehicle=ugv1").is_ok());
    }
}
