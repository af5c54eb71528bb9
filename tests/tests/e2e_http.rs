//! The real server in-process on 127.0.0.1:0, driven over HTTP.

use std::time::Duration;

use base64::Engine as _;
use farsight_client::http::{HttpClient, HttpError};
use farsight_core::pipeline::FrameLimits;
use farsight_proto::{FrameImages, FrameResult, ImageData, ParamValue, Params, pixels};
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::*;
use reqwest::multipart::{Form, Part};

const W: usize = 320;
const H: usize = 240;

fn multipart_form(frame: &farsight_proto::Frame) -> Form {
    // The camera as a person writes it, principal point only when it is given.
    let meta = serde_json::json!({
        "vehicle": frame.vehicle, "seq": frame.seq, "camera": frame.camera,
    });
    let file = |image: &ImageData| match image {
        ImageData::Png { data } => data.clone(),
        other => panic!("multipart needs PNG parts, not {}", other.format_name()),
    };
    let mut form = Form::new().text("meta", meta.to_string());
    match &frame.images {
        FrameImages::Disparity { image, disparity } => {
            form = form
                .part("image", Part::bytes(file(image)).file_name("image.png"))
                .part(
                    "disparity",
                    Part::bytes(file(disparity)).file_name("disp.png"),
                );
        }
        FrameImages::Stereo { left, right } => {
            form = form
                .part("left", Part::bytes(file(left)).file_name("left.png"))
                .part("right", Part::bytes(file(right)).file_name("right.png"));
        }
    }
    form
}

/// Decodes a JSON answer back into a `FrameResult` (mask from its base64 PNG).
fn from_json(mut value: serde_json::Value) -> FrameResult {
    let object = value.as_object_mut().unwrap();
    let png = base64::engine::general_purpose::STANDARD
        .decode(object.remove("mask_png_base64").unwrap().as_str().unwrap())
        .unwrap();
    let mask = pixels::decode_labels(&png, u64::MAX).unwrap().data;
    object.insert("mask".into(), serde_json::to_value(&mask).unwrap());
    serde_json::from_value(value).unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn multipart_and_cbor_give_the_in_process_result() {
    let server = start_with(
        test_config(2),
        pipeline_factory(FrameLimits::default()),
        None,
    )
    .await;
    let frame = png_frame("ugv1", 3, W, H);
    let expected = in_process(&frame);
    assert!(expected.width == W as u32 && expected.mask.len() == W * H);

    let http = reqwest::Client::new();
    let answer = within(
        "multipart frame",
        http.post(format!("{}/v1/frames", server.url()))
            .multipart(multipart_form(&frame))
            .send(),
    )
    .await
    .unwrap();
    assert_eq!(answer.status(), 200);
    let json: serde_json::Value = within("json body", answer.json()).await.unwrap();
    // The cost grid's cells are a JSON array of integers, -1 (unknown) to 100.
    let cells = json["costmap"]["data"]
        .as_array()
        .expect("a grid with cells");
    assert_eq!(cells.len(), 200 * 200);
    assert!(
        cells
            .iter()
            .all(|c| c.as_i64().is_some_and(|c| (-1..=100).contains(&c)))
    );
    assert!(cells.iter().any(|c| c == -1) && cells.iter().any(|c| c.as_i64() >= Some(50)));
    assert_eq!(json["costmap"]["frame_id"], "ugv1/ground");
    assert_eq!(untimed(from_json(json)), expected, "multipart + JSON");

    // The principal point travels in the multipart camera and moves the grid.
    let mut shifted = frame.clone();
    shifted.camera = shifted.camera.with_principal_point(140.0, 100.0);
    let answer = within(
        "multipart frame with a principal point",
        http.post(format!("{}/v1/frames", server.url()))
            .multipart(multipart_form(&shifted))
            .send(),
    )
    .await
    .unwrap();
    let json: serde_json::Value = within("json body", answer.json()).await.unwrap();
    let shifted_result = untimed(from_json(json));
    assert_eq!(shifted_result, in_process(&shifted));
    assert_ne!(shifted_result.costmap, expected.costmap);

    let client = HttpClient::new(&server.url()).unwrap();
    let cbor = within("cbor frame", client.process(&frame)).await.unwrap();
    assert_eq!(untimed(cbor), expected, "CBOR, encoded images");
    let raw = within("raw frame", client.process(&raw_frame("ugv1", 3, W, H)))
        .await
        .unwrap();
    assert_eq!(untimed(raw), expected, "CBOR, raw buffers");
    server.shutdown().await;
}

struct Case {
    name: &'static str,
    content_type: &'static str,
    body: Vec<u8>,
    status: u16,
    code: &'static str,
}

#[tokio::test(flavor = "multi_thread")]
async fn each_bad_input_gets_its_status_and_code() {
    let mut config = test_config(1);
    config.max_body_bytes = 1 << 20;
    config.max_pixels = (W * H) as u64;
    config.client_overrides.retain(|name| name != "svm_gamma");
    let server = start_with(config, pipeline_factory(FrameLimits::default()), None).await;

    let mut mismatched = png_frame("ugv1", 1, W, H);
    if let FrameImages::Disparity { disparity, .. } = &mut mismatched.images {
        *disparity = png_frame("ugv1", 1, W / 2, H).images_disparity();
    }
    let mut bad_param = raw_frame("ugv1", 1, W, H);
    bad_param
        .overrides
        .insert("svm_c".into(), ParamValue::Float(-1.0));
    let mut broken_png = raw_frame("ugv1", 1, W, H);
    if let FrameImages::Disparity { image, .. } = &mut broken_png.images {
        *image = ImageData::Png {
            data: b"\x89PNG\r\n\x1a\n-not-really".to_vec(),
        };
    }
    let with_override = |key: &str, value: ParamValue| {
        let mut frame = raw_frame("ugv1", 1, W, H);
        frame.overrides.insert(key.into(), value);
        cbor(&frame)
    };
    let cases = [
        Case {
            name: "wildcard vehicle",
            content_type: "application/cbor",
            body: cbor(&raw_frame("*", 1, W, H)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "vehicle with a separator",
            content_type: "application/cbor",
            body: cbor(&raw_frame("a/b", 1, W, H)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "10 kB vehicle name",
            content_type: "application/cbor",
            body: cbor(&raw_frame(&"v".repeat(10_000), 1, W, H)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "infinite svm_c",
            content_type: "application/cbor",
            body: with_override("svm_c", ParamValue::Float(f64::INFINITY)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "NaN svm_tolerance",
            content_type: "application/cbor",
            body: with_override("svm_tolerance", ParamValue::Float(f64::NAN)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "svm_tolerance under its floor",
            content_type: "application/cbor",
            body: with_override("svm_tolerance", ParamValue::Float(1e-300)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "override the operator does not allow",
            content_type: "application/cbor",
            body: with_override("svm_gamma", ParamValue::Float(0.5)),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "garbage CBOR",
            content_type: "application/cbor",
            body: b"\xff\xfe".to_vec(),
            status: 400,
            code: "undecodable",
        },
        Case {
            name: "broken PNG",
            content_type: "application/cbor",
            body: cbor(&broken_png),
            status: 400,
            code: "undecodable",
        },
        Case {
            name: "text body",
            content_type: "text/plain",
            body: b"hello".to_vec(),
            status: 415,
            code: "unsupported_media_type",
        },
        Case {
            name: "body over the limit",
            content_type: "application/cbor",
            // Under twice the limit, the server reads the body before it answers, so the
            // client sees the 413 rather than a reset connection.
            body: vec![0; (1 << 20) + (1 << 19)],
            status: 413,
            code: "payload_too_large",
        },
        Case {
            name: "image over the pixel limit",
            content_type: "application/cbor",
            body: cbor(&raw_frame("ugv1", 1, W + 10, H)),
            status: 413,
            code: "payload_too_large",
        },
        Case {
            name: "mismatched sizes",
            content_type: "application/cbor",
            body: cbor(&mismatched),
            status: 422,
            code: "unprocessable",
        },
        Case {
            name: "bad override",
            content_type: "application/cbor",
            body: cbor(&bad_param),
            status: 422,
            code: "unprocessable",
        },
    ];
    let http = reqwest::Client::new();
    for case in cases {
        let answer = within(
            case.name,
            http.post(format!("{}/v1/frames", server.url()))
                .header("content-type", case.content_type)
                .body(case.body)
                .send(),
        )
        .await
        .unwrap();
        assert_eq!(answer.status().as_u16(), case.status, "{}", case.name);
        let body: serde_json::Value = answer.json().await.unwrap();
        assert_eq!(body["error"]["code"], case.code, "{}: {body}", case.name);
        assert!(
            body["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty())
        );
    }

    // Multipart: a missing part, an undecodable part.
    let meta = r#"{"camera": {"focal_px": 500, "baseline_m": 0.12}}"#;
    let image = png_frame("ugv1", 1, W, H).images_image();
    let forms = [
        (
            "missing disparity",
            Form::new()
                .text("meta", meta)
                .part("image", Part::bytes(image.clone())),
            422,
            "unprocessable",
        ),
        (
            "missing meta",
            Form::new().part("image", Part::bytes(image.clone())),
            422,
            "unprocessable",
        ),
        (
            "not an image",
            Form::new()
                .text("meta", meta)
                .part("image", Part::bytes(image))
                .part("disparity", Part::bytes(b"hello".to_vec())),
            400,
            "undecodable",
        ),
        (
            "bad meta",
            Form::new()
                .text("meta", "{")
                .part("left", Part::bytes(vec![1])),
            400,
            "undecodable",
        ),
    ];
    for (name, form, status, code) in forms {
        let answer = within(
            name,
            http.post(format!("{}/v1/frames", server.url()))
                .multipart(form)
                .send(),
        )
        .await
        .unwrap();
        assert_eq!(answer.status().as_u16(), status, "{name}");
        let body: serde_json::Value = answer.json().await.unwrap();
        assert_eq!(body["error"]["code"], code, "{name}: {body}");
    }

    let missing = within(
        "404",
        http.get(format!("{}/v2/nothing", server.url())).send(),
    )
    .await
    .unwrap();
    assert_eq!(missing.status(), 404);
    let metrics = within(
        "metrics",
        http.get(format!("{}/metrics", server.url())).send(),
    )
    .await
    .unwrap()
    .text()
    .await
    .unwrap();
    assert!(
        metrics.contains("farsight_errors_total{transport=\"http\",code=\"payload_too_large\"} 2"),
        "{metrics}"
    );
    server.shutdown().await;
}

/// Helpers to pull one image out of a disparity frame.
trait Parts {
    fn images_image(&self) -> Vec<u8>;
    fn images_disparity(&self) -> ImageData;
}

impl Parts for farsight_proto::Frame {
    fn images_image(&self) -> Vec<u8> {
        match &self.images {
            FrameImages::Disparity {
                image: ImageData::Png { data },
                ..
            } => data.clone(),
            _ => panic!("a PNG disparity frame"),
        }
    }
    fn images_disparity(&self) -> ImageData {
        match &self.images {
            FrameImages::Disparity { disparity, .. } => disparity.clone(),
            _ => panic!("a disparity frame"),
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn bearer_tokens_are_accepted_and_refused() {
    let mut config = test_config(1);
    config.api_tokens = vec!["s3cret".into()];
    let server = start_with(config, fake_processor(Duration::ZERO), None).await;
    let http = reqwest::Client::new();
    let get = |path: &str, token: Option<&str>| {
        let mut request = http.get(format!("{}{path}", server.url()));
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        request.send()
    };
    for (path, token, status) in [
        ("/v1/params", None, 401),
        ("/v1/params", Some("wrong"), 401),
        ("/v1/params", Some("s3cret"), 200),
        ("/metrics", None, 401),
        ("/healthz", None, 200),
        ("/readyz", None, 200),
    ] {
        let answer = within(path, get(path, token)).await.unwrap();
        assert_eq!(answer.status().as_u16(), status, "{path} with {token:?}");
    }
    let refused = HttpClient::new(&server.url()).unwrap();
    let err = within("no token", refused.process(&raw_frame("a", 1, 4, 4)))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Some("unauthorized"));
    let accepted = HttpClient::new(&server.url()).unwrap().with_token("s3cret");
    assert_eq!(
        within("token", accepted.params()).await.unwrap(),
        Params::default()
    );
    assert_eq!(
        within("token frame", accepted.process(&raw_frame("a", 1, 4, 4)))
            .await
            .unwrap()
            .seq,
        1
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_flood_on_a_queue_of_one_gets_503_with_retry_after() {
    let mut config = test_config(1);
    config.queue_capacity = 1;
    let server = start_with(config, fake_processor(Duration::from_millis(300)), None).await;
    let http = reqwest::Client::new();
    let body = cbor(&raw_frame("a", 1, 4, 4));
    let requests = (0..6).map(|_| {
        http.post(format!("{}/v1/frames", server.url()))
            .header("content-type", "application/cbor")
            .body(body.clone())
            .send()
    });
    let answers = within("flood", futures_join_all(requests)).await;
    let mut ok = 0;
    let mut refused = 0;
    for answer in answers {
        let answer = answer.unwrap();
        match answer.status().as_u16() {
            200 => ok += 1,
            503 => {
                refused += 1;
                assert_eq!(answer.headers()["retry-after"], "1");
                let body: serde_json::Value = answer.json().await.unwrap();
                assert_eq!(body["error"]["code"], "overloaded");
            }
            other => panic!("unexpected status {other}"),
        }
    }
    assert!(ok >= 1 && refused >= 1, "{ok} ok, {refused} refused");
    assert_eq!(ok + refused, 6);

    // The client retries on 503; without retries it reports the overload.
    let client = HttpClient::new(&server.url()).unwrap().with_retries(0);
    let clients = (0..4).map(|i| {
        let client = client.clone();
        async move { client.process(&raw_frame("a", i, 4, 4)).await }
    });
    let outcomes = within("flood without retries", futures_join_all(clients)).await;
    assert!(
        outcomes
            .iter()
            .any(|o| matches!(o, Err(HttpError::Overloaded { attempts: 1 })))
    );
    let patient = HttpClient::new(&server.url())
        .unwrap()
        .with_retries(20)
        .with_max_retry_delay(Duration::from_millis(100));
    let clients = (0..4).map(|i| {
        let client = patient.clone();
        async move { client.process(&raw_frame("a", i, 4, 4)).await }
    });
    let outcomes = within("flood with retries", futures_join_all(clients)).await;
    assert!(outcomes.iter().all(Result::is_ok), "{outcomes:?}");
    server.shutdown().await;
}

/// Awaits every future, concurrently, in order (tokio tasks; no extra dependency).
async fn futures_join_all<F, T>(futures: impl IntoIterator<Item = F>) -> Vec<T>
where
    F: std::future::Future<Output = T> + Send + 'static,
    T: Send + 'static,
{
    let handles: Vec<_> = futures.into_iter().map(tokio::spawn).collect();
    let mut out = Vec::with_capacity(handles.len());
    for handle in handles {
        out.push(handle.await.expect("task"));
    }
    out
}

#[tokio::test(flavor = "multi_thread")]
async fn a_panicking_frame_is_a_500_and_the_server_keeps_serving() {
    let server = start_with(test_config(1), fake_processor(Duration::ZERO), None).await;
    let client = HttpClient::new(&server.url()).unwrap();
    let err = within("panic", client.process(&raw_frame("a", 666, 4, 4)))
        .await
        .unwrap_err();
    assert!(
        matches!(&err, HttpError::Api { status: 500, code, .. } if code == "internal"),
        "{err}"
    );
    let ok = within("after panic", client.process(&raw_frame("a", 7, 4, 4)))
        .await
        .unwrap();
    assert_eq!(ok.seq, 7);
    assert!(
        server
            .service
            .state()
            .metrics
            .render(0, 0, 1)
            .contains("farsight_panics_total 1")
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn probes_params_openapi_and_metrics() {
    let server = start_with(test_config(1), fake_processor(Duration::ZERO), None).await;
    let http = reqwest::Client::new();
    let get = |path: &str| http.get(format!("{}{path}", server.url())).send();
    assert_eq!(
        within("healthz", get("/healthz")).await.unwrap().status(),
        200
    );
    assert_eq!(
        within("readyz", get("/readyz")).await.unwrap().status(),
        200
    );
    let params: Params = within("params", get("/v1/params"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(params, Params::default());
    let openapi: serde_json::Value = within("openapi", get("/v1/openapi.json"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(openapi["openapi"], "3.1.0");
    assert!(openapi["paths"]["/v1/frames"]["post"]["responses"]["413"].is_object());
    let client = HttpClient::new(&server.url()).unwrap();
    within("one frame", client.process(&raw_frame("a", 1, 4, 4)))
        .await
        .unwrap();
    let metrics = within("metrics", get("/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for line in [
        "farsight_frames_total{transport=\"http\"} 1",
        "farsight_queue_depth 0",
        "farsight_stage_duration_seconds_count{stage=\"queue\"} 1",
        "farsight_request_duration_seconds_count{transport=\"http\"} 1",
    ] {
        assert!(
            metrics.lines().any(|l| l == line),
            "missing `{line}` in\n{metrics}"
        );
    }
    server.shutdown().await;
}

/// `Accept` is negotiated with its qualities (`q=0`: not acceptable), and the frame
/// route's refusals are counted once each, whether the extractor or the processing
/// refused them.
#[tokio::test(flavor = "multi_thread")]
async fn accept_q_zero_refuses_cbor_and_each_refusal_is_counted_once() {
    let server = start_with(test_config(1), fake_processor(Duration::ZERO), None).await;
    let http = reqwest::Client::new();
    let url = format!("{}/v1/frames", server.url());
    let body = cbor(&raw_frame("ugv1", 1, 4, 4));
    for (accept, content_type) in [
        ("application/cbor;q=0, application/json", "application/json"),
        ("application/cbor", "application/cbor"),
        ("application/json, application/cbor", "application/cbor"),
        (
            "application/cbor;q=0.5, application/json",
            "application/json",
        ),
    ] {
        let answer = within(
            accept,
            http.post(&url)
                .header("content-type", "application/cbor")
                .header("accept", accept)
                .body(body.clone())
                .send(),
        )
        .await
        .unwrap();
        assert_eq!(answer.status(), 200, "{accept}");
        assert_eq!(answer.headers()["content-type"], content_type, "{accept}");
        let bytes = answer.bytes().await.unwrap();
        let seq = if content_type == "application/json" {
            from_json(serde_json::from_slice(&bytes).unwrap()).seq
        } else {
            ciborium::from_reader::<FrameResult, _>(&bytes[..])
                .unwrap()
                .seq
        };
        assert_eq!(seq, 1, "{accept}");
    }
    // One refused by the extractor (415), one by the processing (422).
    let wrong = within(
        "415",
        http.post(&url)
            .header("content-type", "text/plain")
            .body("x")
            .send(),
    )
    .await
    .unwrap();
    assert_eq!(wrong.status(), 415);
    let mut unknown = raw_frame("ugv1", 2, 4, 4);
    unknown
        .overrides
        .insert("no_such_parameter".into(), ParamValue::Float(1.0));
    let refused = within(
        "422",
        http.post(&url)
            .header("content-type", "application/cbor")
            .body(cbor(&unknown))
            .send(),
    )
    .await
    .unwrap();
    assert_eq!(refused.status(), 422);
    let metrics = server.service.state().metrics.render(0, 0, 1);
    for line in [
        "farsight_errors_total{transport=\"http\",code=\"unsupported_media_type\"} 1",
        "farsight_errors_total{transport=\"http\",code=\"unprocessable\"} 1",
        "farsight_frames_total{transport=\"http\"} 4",
        "farsight_request_duration_seconds_count{transport=\"http\"} 4",
    ] {
        assert!(
            metrics.lines().any(|l| l == line),
            "missing `{line}` in\n{metrics}"
        );
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn graceful_shutdown_finishes_frames_in_flight() {
    let server = start_with(
        test_config(1),
        fake_processor(Duration::from_millis(500)),
        None,
    )
    .await;
    let url = server.url();
    let client = HttpClient::new(&url).unwrap();
    let in_flight = tokio::spawn(async move { client.process(&raw_frame("a", 5, 4, 4)).await });
    let state = std::sync::Arc::clone(server.service.state());
    within("frame in flight", async {
        while state.pool.in_flight() == 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    server.shutdown().await;
    let answered = within("in-flight answer", in_flight)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(answered.seq, 5);
    let after = HttpClient::new(&url)
        .unwrap()
        .with_timeout(Duration::from_secs(2));
    assert!(matches!(
        within("after shutdown", after.ready()).await,
        Err(HttpError::Transport(_))
    ));
}

/// Incompressible RGB bytes (a PNG of them is slightly larger than the raw pixels).
fn noise(len: usize, seed: u64) -> Vec<u8> {
    let mut x = seed;
    (0..len)
        .map(|_| {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (x >> 56) as u8
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn multipart_bodies_honour_max_body_bytes() {
    let mut config = test_config(1);
    config.max_body_bytes = 8 << 20;
    let server = start_with(config, fake_processor(Duration::ZERO), None).await;
    let (w, h) = (1200, 1000);
    let left = pixels::encode_rgb_png(w, h, noise(w * h * 3, 1));
    let right = pixels::encode_rgb_png(w, h, noise(w * h * 3, 2));
    // Over axum's default multipart limit of 2 MiB, under the server's 8 MiB.
    assert!(left.len() + right.len() > 6 << 20 && left.len() + right.len() < 8 << 20);
    let meta = r#"{"vehicle": "ugv1", "camera": {"focal_px": 500, "baseline_m": 0.12}}"#;
    let form = |parts: &[(&'static str, &Vec<u8>)]| {
        parts
            .iter()
            .fold(Form::new().text("meta", meta), |form, (name, data)| {
                form.part(*name, Part::bytes((*data).clone()).file_name("x.png"))
            })
    };
    let http = reqwest::Client::new();
    let post = |form: Form| {
        http.post(format!("{}/v1/frames", server.url()))
            .multipart(form)
            .send()
    };
    let answer = within(
        "multipart under the limit",
        post(form(&[("left", &left), ("right", &right)])),
    )
    .await
    .unwrap();
    assert_eq!(answer.status(), 200, "{:?}", answer.text().await);
    let answer = within(
        "multipart over the limit",
        post(form(&[
            ("left", &left),
            ("right", &right),
            ("image", &left),
        ])),
    )
    .await
    .unwrap();
    assert_eq!(answer.status(), 413);
    let body: serde_json::Value = answer.json().await.unwrap();
    assert_eq!(body["error"]["code"], "payload_too_large", "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains(&(8u64 << 20).to_string())),
        "{body}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_wrong_method_gets_the_json_error_body() {
    let server = start_with(test_config(1), fake_processor(Duration::ZERO), None).await;
    let answer = within(
        "GET /v1/frames",
        reqwest::get(format!("{}/v1/frames", server.url())),
    )
    .await
    .unwrap();
    assert_eq!(answer.status(), 405);
    let body: serde_json::Value = answer.json().await.unwrap();
    assert_eq!(body["error"]["code"], "method_not_allowed", "{body}");
    server.shutdown().await;
}

/// The compose file's health probe, run as Docker runs it (`CMD`: no shell of its own),
/// passes against a ready server and fails where nothing listens.
#[tokio::test(flavor = "multi_thread")]
async fn the_compose_health_probe_passes_against_a_ready_server() {
    let compose = include_str!("../../docker/compose.yaml");
    let line = compose
        .lines()
        .find_map(|l| l.trim().strip_prefix("test: "))
        .expect("the server's healthcheck in docker/compose.yaml");
    let argv: Vec<String> = serde_json::from_str(line).unwrap();
    // Not CMD-SHELL: /bin/sh is dash in the image, and dash has no /dev/tcp.
    assert_eq!(argv[..3], ["CMD", "bash", "-c"]);
    let server = start(1).await;
    let port = server.url().rsplit(':').next().unwrap().to_owned();
    let probe = |port: String| {
        let script = argv[3].replace("127.0.0.1/8080", &format!("127.0.0.1/{port}"));
        let (program, args) = (argv[1].clone(), argv[2].clone());
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(program)
                .args([args, script])
                .status()
                .unwrap()
        })
    };
    assert!(probe(port).await.unwrap().success(), "ready server");
    assert!(
        !probe(free_port().to_string()).await.unwrap().success(),
        "nothing listening"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_shutdown_past_its_deadline_gives_up_on_the_frame_in_flight() {
    let server = start_with(test_config(1), fake_processor(Duration::from_secs(5)), None).await;
    let url = format!("{}/v1/frames", server.url());
    let body = cbor(&raw_frame("ugv1", 1, 64, 48));
    let in_flight = tokio::spawn(async move {
        reqwest::Client::new()
            .post(url)
            .header("content-type", "application/cbor")
            .body(body)
            .send()
            .await
    });
    // Until the worker has the frame.
    within("the frame in flight", async {
        while server.service.state().pool.in_flight() == 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    let started = std::time::Instant::now();
    let outcome = server
        .service
        .shutdown_within(Duration::from_millis(300))
        .await;
    assert!(
        matches!(
            outcome,
            Err(farsight_server::service::ServiceError::ShutdownTimeout(_))
        ),
        "{outcome:?}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "the deadline held: {:?}",
        started.elapsed()
    );
    in_flight.abort();
}

/// One worker thread for the whole runtime: a decode on it would stall every connection.
#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn a_slow_decode_on_one_connection_does_not_delay_healthz_on_another() {
    let server = start_with(test_config(1), fake_processor(Duration::ZERO), None).await;
    // A CBOR frame whose decoding takes a while: two million (unknown) overrides.
    let mut frame = raw_frame("ugv1", 1, 8, 8);
    frame.overrides = (0..2_000_000)
        .map(|i| (format!("k{i}"), farsight_proto::ParamValue::Float(1.0)))
        .collect();
    let body = cbor(&frame);
    assert!(body.len() < 32 << 20, "within max_body_bytes");
    let url = format!("{}/v1/frames", server.url());
    let post = tokio::spawn(async move {
        reqwest::Client::new()
            .post(url)
            .header("content-type", "application/cbor")
            .body(body)
            .send()
            .await
            .map(|r| r.status().as_u16())
    });
    let healthz = format!("{}/healthz", server.url());
    let client = reqwest::Client::new();
    let decode_started = std::time::Instant::now();
    let (mut probes, mut worst) = (0, Duration::ZERO);
    while !post.is_finished() {
        let started = std::time::Instant::now();
        let status = client.get(&healthz).send().await.unwrap().status();
        assert_eq!(status, 200);
        worst = worst.max(started.elapsed());
        probes += 1;
    }
    assert_eq!(post.await.unwrap().unwrap(), 422, "decoded, then refused");
    assert!(
        probes >= 3,
        "the decode was long enough to probe ({probes} probes)"
    );
    // Had the decode run on the runtime's one thread, a probe would have waited for most
    // of it; a probe may still meet the machine's own scheduling delays (a busy 2-core
    // machine running other tests: one of 39 557 probes took 259 ms once).
    let decoding = decode_started.elapsed();
    assert!(
        worst < (decoding / 4).max(Duration::from_millis(200)),
        "/healthz waited {worst:?} behind a decode of {decoding:?} ({probes} probes)"
    );
}

mod slow_clients {
    use std::time::{Duration, Instant};

    use farsight_server::service::listener::ConnectionLimits;
    use farsight_tests::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpStream;

    async fn server(max_connections: usize, header_timeout: Duration) -> TestServer {
        let mut config = test_config(1);
        config.connections = ConnectionLimits {
            max_connections,
            header_timeout,
        };
        start_with(config, fake_processor(Duration::from_millis(300)), None).await
    }

    fn addr(server: &TestServer) -> String {
        server.service.http_addr().to_string()
    }

    /// Reads until the server closes the connection; what it sent.
    async fn until_closed(stream: &mut TcpStream) -> String {
        let mut seen = Vec::new();
        let _ = stream.read_to_end(&mut seen).await;
        String::from_utf8_lossy(&seen).into_owned()
    }

    async fn healthz_answers(addr: &str) -> bool {
        let mut stream = TcpStream::connect(addr).await.unwrap();
        stream
            .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .await
            .unwrap();
        until_closed(&mut stream).await.starts_with("HTTP/1.1 200")
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn dripped_headers_and_idle_connections_are_cut_off() {
        let server = server(64, Duration::from_millis(500)).await;
        let addr = addr(&server);
        // A head dripped a byte every 100 ms never completes: closed at the timeout.
        let mut drip = TcpStream::connect(&addr).await.unwrap();
        let started = Instant::now();
        drip.write_all(b"GET /healthz HTTP/1.1\r\n").await.unwrap();
        let dripping = async {
            for _ in 0..100 {
                tokio::time::sleep(Duration::from_millis(100)).await;
                if drip.write_all(b"X").await.is_err() {
                    break;
                }
            }
        };
        within("the dripping client cut off", dripping).await;
        let cut = started.elapsed();
        assert!(cut < Duration::from_secs(3), "dripped for {cut:?}");
        assert!(healthz_answers(&addr).await, "others are served meanwhile");
        // A kept-alive connection that goes quiet after its request: closed as well.
        let mut idle = TcpStream::connect(&addr).await.unwrap();
        idle.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        let started = Instant::now();
        let seen = within("the idle connection closed", until_closed(&mut idle)).await;
        assert!(seen.starts_with("HTTP/1.1 200"), "{seen}");
        let idle_for = started.elapsed();
        assert!(
            idle_for < Duration::from_secs(3),
            "idle connection kept {idle_for:?}"
        );
        server.shutdown().await;
    }

    /// Asks for `/healthz` on a kept-alive connection and reads the whole answer: once it
    /// is in, the server holds this connection (and one of its connection permits).
    async fn healthz_kept_alive(stream: &mut TcpStream) -> String {
        stream
            .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        let mut seen = Vec::new();
        let mut chunk = [0; 1024];
        while !seen.ends_with(b"{\"status\":\"ok\"}") {
            let n = stream.read(&mut chunk).await.unwrap();
            assert!(n > 0, "closed after {:?}", String::from_utf8_lossy(&seen));
            seen.extend_from_slice(&chunk[..n]);
        }
        String::from_utf8_lossy(&seen).into_owned()
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn past_the_connection_limit_clients_wait_for_a_free_one() {
        let server = server(4, Duration::from_secs(30)).await;
        let addr = addr(&server);
        // Until the server holds all four: each has had an answer, and stays open.
        let mut held = Vec::new();
        for _ in 0..4 {
            let mut stream = TcpStream::connect(&addr).await.unwrap();
            let answer = within("a held connection served", healthz_kept_alive(&mut stream)).await;
            assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
            held.push(stream);
        }
        let mut fifth = tokio::spawn({
            let addr = addr.clone();
            async move { healthz_answers(&addr).await }
        });
        // The one wait that cannot be a condition: that nothing happens. Meanwhile the
        // server goes on answering the connections it holds, so it is not merely slow.
        let window = Instant::now();
        while window.elapsed() < Duration::from_millis(500) {
            let answer = within(
                "a held connection still served",
                healthz_kept_alive(&mut held[0]),
            )
            .await;
            assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
            assert!(
                tokio::time::timeout(Duration::from_millis(50), &mut fifth)
                    .await
                    .is_err(),
                "a fifth connection was served past the limit"
            );
        }
        held.pop();
        assert!(
            within("the fifth served once one closed", fifth)
                .await
                .unwrap(),
            "the fifth connection is answered"
        );
        drop(held);
        server.shutdown().await;
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_full_queue_answers_503_before_the_body() {
        let mut config = test_config(1);
        config.queue_capacity = 1;
        let server = start_with(config, fake_processor(Duration::from_secs(2)), None).await;
        let addr = addr(&server);
        let url = server.url();
        let body = cbor(&raw_frame("ugv1", 1, 16, 16));
        // One frame in the worker, then one in the queue.
        let mut busy = Vec::new();
        for (vehicle, in_flight, queued) in [("a", 1, 0), ("b", 1, 1)] {
            let body = cbor(&raw_frame(vehicle, 1, 16, 16));
            let url = format!("{url}/v1/frames");
            busy.push(tokio::spawn(async move {
                reqwest::Client::new()
                    .post(url)
                    .header("content-type", "application/cbor")
                    .body(body)
                    .send()
                    .await
            }));
            let pool = &server.service.state().pool;
            within("the frame taken", async {
                while pool.in_flight() < in_flight || pool.queue_depth() < queued {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            })
            .await;
        }
        // Headers announce a body that is never sent: the answer comes anyway.
        let mut stream = TcpStream::connect(&addr).await.unwrap();
        let head = format!(
            "POST /v1/frames HTTP/1.1\r\nHost: x\r\nContent-Type: application/cbor\r\n\
             Content-Length: {}\r\n\r\n",
            body.len() * 1000
        );
        stream.write_all(head.as_bytes()).await.unwrap();
        let mut answer = vec![0; 12];
        within("the early 503", stream.read_exact(&mut answer))
            .await
            .unwrap();
        assert_eq!(&answer[..], b"HTTP/1.1 503");
        for b in busy {
            b.abort();
        }
        server.shutdown().await;
    }
}
