//! The OpenAPI 3.1 description served at `GET /v1/openapi.json`.
//!
//! The wire types live in `farsight-proto`, which derives serde only. The parameter
//! schema is generated from [`Params`] itself (names and defaults from
//! `Params::default()` serialised, JSON types from the values); the frame and result
//! schemas are written out here and a test checks them against a serialised
//! [`FrameResult`] and [`Frame`], so a field added to the types fails the build's tests
//! until it is described. (schemars could derive them, but only by annotating every
//! `serde_bytes` field in `proto`, which this crate does not own.)

use farsight_proto::Params;
use serde_json::{Value, json};

fn json_type(value: &Value) -> &'static str {
    match value {
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_f64() => "number",
        Value::Number(_) => "integer",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
        Value::Null => "null",
    }
}

/// The `Params` schema, generated from the defaults.
fn params_schema() -> Value {
    let defaults = serde_json::to_value(Params::default()).expect("Params serialise to JSON");
    let properties: serde_json::Map<String, Value> = Params::NAMES
        .iter()
        .map(|name| {
            let default = defaults[*name].clone();
            let ty = json_type(&default);
            // Floats whose default is a whole number serialise as e.g. 7.0: still "number".
            (
                (*name).to_owned(),
                json!({ "type": ty, "default": default }),
            )
        })
        .collect();
    json!({ "type": "object", "additionalProperties": false, "properties": properties })
}

fn image_data_schema() -> Value {
    let file = |format: &str| {
        json!({ "type": "object", "required": ["format", "data"], "properties": {
            "format": { "const": format },
            "data": { "type": "string", "format": "binary", "description": "file bytes (a CBOR byte string)" } } })
    };
    let raw = |format: &str, bytes: &str| {
        json!({ "type": "object", "required": ["format", "width", "height", "data"], "properties": {
            "format": { "const": format },
            "width": { "type": "integer" }, "height": { "type": "integer" },
            "data": { "type": "string", "format": "binary", "description": bytes } } })
    };
    json!({ "oneOf": [
        file("png"), file("jpeg"),
        raw("rgb8", "width*height*3 bytes, R G B per pixel, row-major"),
        raw("gray8", "width*height bytes"),
        raw("disparity_f32_le", "width*height little-endian f32; NaN or <= 0 invalid"),
    ] })
}

fn frame_schema() -> Value {
    json!({ "type": "object", "required": ["vehicle", "seq", "camera", "images"], "properties": {
        "vehicle": { "type": "string" },
        "seq": { "type": "integer" },
        "timestamp_ns": { "type": "integer", "default": 0 },
        "camera": { "$ref": "#/components/schemas/Camera" },
        "images": { "oneOf": [
            { "type": "object", "required": ["kind", "left", "right"], "properties": {
                "kind": { "const": "stereo" },
                "left": { "$ref": "#/components/schemas/ImageData" },
                "right": { "$ref": "#/components/schemas/ImageData" } } },
            { "type": "object", "required": ["kind", "image", "disparity"], "properties": {
                "kind": { "const": "disparity" },
                "image": { "$ref": "#/components/schemas/ImageData" },
                "disparity": { "$ref": "#/components/schemas/ImageData" } } } ] },
        "overrides": { "type": "object", "description": "Params by name, this frame only",
            "additionalProperties": { "type": ["boolean", "integer", "number", "string"] } } } })
}

fn result_properties(mask: Value) -> Value {
    let uint = json!({ "type": "integer", "minimum": 0 });
    let floats = json!({ "type": "array", "items": { "type": "number" } });
    let stages = [
        "decode",
        "stereo",
        "ground",
        "labels",
        "features",
        "saliency",
        "svm_train",
        "classify",
        "total",
    ];
    let counts = [
        "near_field_pixels",
        "basic_ground",
        "basic_obstacle",
        "kept_ground",
        "kept_obstacle",
        "training_ground",
        "training_obstacle",
    ];
    json!({
        "vehicle": { "type": "string" }, "seq": uint,
        "status": { "enum": ["ok", "degenerate"] },
        "degenerate": { "type": "object", "properties": {
            "reason": { "enum": ["no_near_field", "no_ground_plane", "one_class", "too_few_training_patches"] },
            "message": { "type": "string" } } },
        "width": uint, "height": uint, "patch_size": uint, "patches_x": uint, "patches_y": uint,
        "mask": mask,
        "decision_values": floats, "support_vectors": uint,
        "feature_names": { "type": "array", "items": { "type": "string" } },
        "feature_weights": floats,
        "ground_plane": { "type": "object", "properties": {
            "a": { "type": "number" }, "b": { "type": "number" }, "c": { "type": "number" },
            "inliers": uint, "camera_height_m": { "type": "number" }, "tilt_deg": { "type": "number" } } },
        "label_counts": { "type": "object", "properties":
            counts.iter().map(|c| ((*c).to_owned(), uint.clone())).collect::<serde_json::Map<_, _>>() },
        "timings_ms": { "type": "object", "properties":
            stages.iter().map(|s| ((*s).to_owned(), json!({ "type": "number" }))).collect::<serde_json::Map<_, _>>() },
        "skipped_frames": { "type": "integer", "minimum": 0,
            "description": "older frames of this vehicle dropped unprocessed since the previous result (Zenoh pub/sub)" },
    })
}

fn result_schema(json_form: bool) -> Value {
    let mut properties = result_properties(json!({
        "type": "string", "format": "binary",
        "description": "width*height label codes (0 ground, 1 obstacle, 2 unknown), row-major" }));
    if json_form {
        let object = properties.as_object_mut().expect("an object");
        object.remove("mask");
        object.insert(
            "mask_png_base64".into(),
            json!({ "type": "string", "contentEncoding": "base64",
            "contentMediaType": "image/png",
            "description": "8-bit grey PNG whose pixel values are the label codes" }),
        );
    }
    json!({ "type": "object", "properties": properties })
}

fn error_response(description: &str) -> Value {
    json!({ "description": description, "content": { "application/json": {
        "schema": { "$ref": "#/components/schemas/Error" } } } })
}

/// The whole document.
pub fn document() -> Value {
    json!({
        "openapi": "3.1.0",
        "info": { "title": "farsight", "version": env!("CARGO_PKG_VERSION"),
            "description": "Per-frame self-supervised near-to-far traversability learning." },
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } },
            "schemas": {
                "Params": params_schema(),
                "Camera": { "type": "object", "required": ["focal_px", "baseline_m"], "properties": {
                    "focal_px": { "type": "number" }, "baseline_m": { "type": "number" } } },
                "ImageData": image_data_schema(),
                "Frame": frame_schema(),
                "FrameResult": result_schema(false),
                "FrameResultJson": result_schema(true),
                "Error": { "type": "object", "required": ["error"], "properties": { "error": {
                    "type": "object", "required": ["code", "message"], "properties": {
                        "code": { "type": "string" }, "message": { "type": "string" } } } } },
            }
        },
        "security": [ { "bearer": [] } ],
        "paths": {
            "/v1/frames": { "post": {
                "summary": "Run one learning cycle on a frame",
                "requestBody": { "required": true, "content": {
                    "application/cbor": { "schema": { "$ref": "#/components/schemas/Frame" } },
                    "multipart/form-data": { "schema": { "type": "object", "required": ["meta"], "properties": {
                        "meta": { "type": "string", "description": "JSON: vehicle, seq, timestamp_ns, camera, overrides" },
                        "left": { "type": "string", "format": "binary" },
                        "right": { "type": "string", "format": "binary" },
                        "image": { "type": "string", "format": "binary" },
                        "disparity": { "type": "string", "format": "binary",
                            "description": "16-bit grey PNG, value = disparity x 256, 0 = invalid" } } } } } },
                "responses": {
                    "200": { "description": "the result, by Accept", "content": {
                        "application/json": { "schema": { "$ref": "#/components/schemas/FrameResultJson" } },
                        "application/cbor": { "schema": { "$ref": "#/components/schemas/FrameResult" } } } },
                    "400": error_response("undecodable body or image"),
                    "401": error_response("missing or wrong bearer token"),
                    "413": error_response("body or image over the limits"),
                    "415": error_response("unsupported content type"),
                    "422": error_response("missing parts, mismatched image sizes, bad parameters or camera"),
                    "500": error_response("internal error on this frame"),
                    "503": error_response("queue full: retry after Retry-After seconds"),
                    "504": error_response("not done within the request time limit"),
                } } },
            "/v1/params": { "get": { "summary": "The base parameters", "responses": {
                "200": { "description": "Params", "content": { "application/json": {
                    "schema": { "$ref": "#/components/schemas/Params" } } } } } } },
            "/v1/openapi.json": { "get": { "summary": "This document", "responses": {
                "200": { "description": "OpenAPI 3.1" } } } },
            "/metrics": { "get": { "summary": "Prometheus metrics", "responses": {
                "200": { "description": "text exposition format 0.0.4",
                    "content": { "text/plain": {} } } } } },
            "/healthz": { "get": { "summary": "Liveness", "security": [], "responses": {
                "200": { "description": "serving" } } } },
            "/readyz": { "get": { "summary": "Readiness", "security": [], "responses": {
                "200": { "description": "accepting frames" },
                "503": error_response("shutting down") } } },
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::workers::tests::{echo, tiny_frame};

    fn keys(value: &Value) -> Vec<String> {
        let mut keys: Vec<String> = value.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        keys
    }

    #[test]
    fn schemas_describe_every_field_of_the_types() {
        let doc = document();
        let schemas = &doc["components"]["schemas"];
        let mut result = echo(&tiny_frame("v", 1));
        result.degenerate = Some(farsight_proto::Degenerate {
            reason: farsight_proto::DegenerateReason::OneClass,
            message: String::new(),
        });
        result.ground_plane = Some(farsight_proto::GroundPlane {
            a: 0.0,
            b: 0.0,
            c: 0.0,
            inliers: 0,
            camera_height_m: 0.0,
            tilt_deg: 0.0,
        });
        let value = serde_json::to_value(&result).unwrap();
        let described = &schemas["FrameResult"]["properties"];
        assert_eq!(keys(described), keys(&value));
        for nested in ["label_counts", "timings_ms", "ground_plane", "degenerate"] {
            assert_eq!(
                keys(&described[nested]["properties"]),
                keys(&value[nested]),
                "{nested}"
            );
        }
        let mut frame = serde_json::to_value(tiny_frame("v", 1)).unwrap();
        frame["overrides"] = json!({});
        assert_eq!(keys(&schemas["Frame"]["properties"]), keys(&frame));
        let params = serde_json::to_value(Params::default()).unwrap();
        assert_eq!(keys(&schemas["Params"]["properties"]), keys(&params));
    }
}
