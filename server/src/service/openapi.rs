//! The OpenAPI 3.1 description served at `GET /v1/openapi.json`.
//!
//! The component schemas are generated from the wire types of `farsight-proto` by
//! schemars (proto feature `schema`), which reads the serde attributes (`rename_all`,
//! `tag`, `untagged`, `default`, `deny_unknown_fields`) and turns doc comments into
//! descriptions, so a field added to a type is described the moment it exists. OpenAPI
//! 3.1 schemas are JSON Schema 2020-12, which schemars emits; its generator is pointed
//! at `#/components/schemas`, so its `$ref`s resolve inside this document, and every
//! definition it collects becomes a component. The schemas describe what the server
//! accepts (schemars' deserialize contract: fields with a serde default are optional),
//! which every value the server writes also satisfies.
//!
//! Two things are not a Rust type and are written here: the paths (routes, not types;
//! they only reference components) and `FrameResultJson`, the HTTP JSON answer, which
//! `result_json_form` derives from the generated `FrameResult` schema.

use farsight_proto::{ErrorBody, Frame, FrameResult, Params};
use schemars::JsonSchema;
use schemars::generate::SchemaSettings;
use serde_json::{Map, Value, json};

/// The JSON pointer of the component schemas; every `$ref` points below it.
const COMPONENTS: &str = "/components/schemas";

/// The component name of the JSON answer's result (not a Rust type: see [`result_json_form`]).
const FRAME_RESULT_JSON: &str = "FrameResultJson";

/// A `$ref` to the component `name`.
fn component_ref(name: &str) -> Value {
    json!({ "$ref": format!("#{COMPONENTS}/{name}") })
}

/// A `$ref` to the component generated for `T`.
fn schema_ref<T: JsonSchema>() -> Value {
    component_ref(&T::schema_name())
}

/// Every component schema: the types the paths name, everything they reference, and
/// the JSON form of the result.
fn component_schemas() -> Map<String, Value> {
    let mut generator = SchemaSettings::draft2020_12()
        .with(|settings| {
            settings.definitions_path = COMPONENTS.into();
            // The components are subschemas of this document, not documents of their own.
            settings.meta_schema = None;
        })
        .into_generator();
    // Each call adds the type and every type it references to the definitions; the
    // returned `$ref`s are rebuilt by the paths with `schema_ref`.
    let _ = generator.subschema_for::<Frame>();
    let _ = generator.subschema_for::<FrameResult>();
    let _ = generator.subschema_for::<Params>();
    let _ = generator.subschema_for::<ErrorBody>();
    let mut schemas = generator.take_definitions(true);
    if let Some(json_form) = schemas
        .get(&*FrameResult::schema_name())
        .map(result_json_form)
    {
        schemas.insert(FRAME_RESULT_JSON.to_owned(), json_form);
    }
    schemas
}

/// The HTTP JSON answer's form of the generated `FrameResult` schema.
///
/// `codec::result_to_json` replaces the `mask` byte string (awkward in JSON) by
/// `mask_png_base64`, the same label codes as an 8-bit grey PNG in base64; this makes
/// the same edit to the schema: the `mask` property and its `required` entry become
/// `mask_png_base64`. Everything else is the generated schema, unchanged.
fn result_json_form(result: &Value) -> Value {
    let mut schema = result.clone();
    if let Some(object) = schema.as_object_mut() {
        if let Some(properties) = object.get_mut("properties").and_then(Value::as_object_mut) {
            properties.remove("mask");
            properties.insert(
                "mask_png_base64".into(),
                json!({ "type": "string", "contentEncoding": "base64",
                    "contentMediaType": "image/png",
                    "description": "8-bit grey PNG, width x height, whose pixel values are the label codes (0 ground, 1 obstacle, 2 unknown)" }),
            );
        }
        if let Some(required) = object.get_mut("required").and_then(Value::as_array_mut) {
            for name in required.iter_mut().filter(|name| *name == "mask") {
                *name = "mask_png_base64".into();
            }
        }
        object.insert(
            "description".into(),
            "The result of one learning cycle as the HTTP JSON answer: `FrameResult` with \
            `mask` replaced by `mask_png_base64`."
                .into(),
        );
    }
    schema
}

fn error_response(description: &str) -> Value {
    json!({ "description": description, "content": { "application/json": {
        "schema": schema_ref::<ErrorBody>() } } })
}

/// The whole document.
pub fn document() -> Value {
    json!({
        "openapi": "3.1.0",
        "info": { "title": "farsight", "version": env!("CARGO_PKG_VERSION"),
            "description": "Per-frame self-supervised near-to-far traversability learning." },
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } },
            "schemas": component_schemas(),
        },
        "security": [ { "bearer": [] } ],
        "paths": {
            "/v1/frames": { "post": {
                "summary": "Run one learning cycle on a frame",
                "requestBody": { "required": true, "content": {
                    "application/cbor": { "schema": schema_ref::<Frame>() },
                    "multipart/form-data": { "schema": { "type": "object", "required": ["meta"], "properties": {
                        "meta": { "type": "string", "description": "JSON: vehicle, seq, timestamp_ns, camera, overrides" },
                        "left": { "type": "string", "format": "binary" },
                        "right": { "type": "string", "format": "binary" },
                        "image": { "type": "string", "format": "binary" },
                        "disparity": { "type": "string", "format": "binary",
                            "description": "16-bit grey PNG, value = disparity x 256, 0 = invalid" } } } } } },
                "responses": {
                    "200": { "description": "the result, by Accept", "content": {
                        "application/json": { "schema": component_ref(FRAME_RESULT_JSON) },
                        "application/cbor": { "schema": schema_ref::<FrameResult>() } } },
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
                    "schema": schema_ref::<Params>() } } } } } },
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
    use crate::service::codec::result_to_json;
    use crate::service::workers::tests::{echo, tiny_frame};
    use farsight_proto::{
        Degenerate, DegenerateReason, FrameImages, GroundPlane, ImageData, ParamValue, Status,
    };

    /// A validator for the component `name`, its `$ref`s resolved inside the document.
    fn validator(doc: &Value, name: &str) -> jsonschema::Validator {
        let schema = json!({
            "$ref": format!("#{COMPONENTS}/{name}"),
            "components": { "schemas": doc["components"]["schemas"].clone() },
        });
        jsonschema::draft202012::new(&schema).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    /// Whether serde reads `value` as the type of component `name` (`None`: not a type).
    fn serde_accepts(name: &str, value: &Value) -> Option<bool> {
        let value = value.clone();
        match name {
            "Frame" => Some(serde_json::from_value::<Frame>(value).is_ok()),
            "FrameResult" => Some(serde_json::from_value::<FrameResult>(value).is_ok()),
            "Params" => Some(serde_json::from_value::<Params>(value).is_ok()),
            "ErrorBody" => Some(serde_json::from_value::<ErrorBody>(value).is_ok()),
            _ => None,
        }
    }

    /// A result with every optional field set.
    fn degenerate_result() -> FrameResult {
        let mut result = echo(&tiny_frame("v", 1));
        result.status = Status::Degenerate;
        result.degenerate = Some(Degenerate {
            reason: DegenerateReason::OneClass,
            message: "only ground".into(),
        });
        result.ground_plane = Some(GroundPlane {
            a: 0.01,
            b: 0.2,
            c: -30.0,
            inliers: 1,
            camera_height_m: 1.2,
            tilt_deg: 3.0,
        });
        result.frame_plane = result.ground_plane;
        result.feature_names = vec!["l_mean".into()];
        result.feature_weights = vec![1.0];
        result.skipped_frames = 2;
        result.costmap = Some(farsight_proto::Costmap {
            frame_id: "v/ground".into(),
            resolution_m: 0.2,
            width: 2,
            height: 1,
            origin_x_m: 0.0,
            origin_y_m: -0.1,
            data: vec![-1, 100],
        });
        result.model_source = Some(farsight_proto::ModelSource::Memory);
        result.memory_models = vec![farsight_proto::MemoryModel {
            age_frames: 2,
            support_vectors: 9,
            weight: 1.0,
        }];
        result.own_weight = Some(0.0);
        result
    }

    /// A stereo frame of PNG files with one override of every [`ParamValue`] kind.
    fn stereo_frame() -> Frame {
        let png = ImageData::Png {
            data: vec![0x89, b'P', b'N', b'G'],
        };
        let mut frame = tiny_frame("ugv1", 9);
        frame.timestamp_ns = 1_700_000_000_000_000_000;
        frame.images = FrameImages::Stereo {
            left: png.clone(),
            right: png,
        };
        frame.overrides = [
            ("labeling", ParamValue::Text("basic".into())),
            ("patch_size", ParamValue::Integer(8)),
            ("svm_c", ParamValue::Float(2.5)),
            ("bogus_flag", ParamValue::Bool(true)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        frame
    }

    #[test]
    fn schemas_accept_serialised_values_and_reject_bad_ones() {
        let doc = document();
        let frame = serde_json::to_value(tiny_frame("v", 1)).unwrap();
        let mut bogus_kind = frame.clone();
        bogus_kind["images"]["kind"] = "bogus".into();
        let mut byte_out_of_range = frame.clone();
        byte_out_of_range["images"]["image"]["data"] = json!([256]);
        let mut raw_without_width = frame.clone();
        raw_without_width["images"]["image"]
            .as_object_mut()
            .unwrap()
            .remove("width");
        let result = serde_json::to_value(degenerate_result()).unwrap();
        let mut bad_reason = result.clone();
        bad_reason["degenerate"]["reason"] = "tired".into();
        let answer = result_to_json(&degenerate_result());
        let mut answer_without_mask = answer.clone();
        answer_without_mask
            .as_object_mut()
            .unwrap()
            .remove("mask_png_base64");
        let cases = [
            ("a disparity frame", "Frame", frame, true),
            (
                "a stereo frame with overrides",
                "Frame",
                serde_json::to_value(stereo_frame()).unwrap(),
                true,
            ),
            ("images of kind bogus", "Frame", bogus_kind, false),
            ("an image byte of 256", "Frame", byte_out_of_range, false),
            (
                "a raw image without width",
                "Frame",
                raw_without_width,
                false,
            ),
            ("a degenerate result", "FrameResult", result.clone(), true),
            (
                "an unknown degenerate reason",
                "FrameResult",
                bad_reason,
                false,
            ),
            ("the JSON answer", FRAME_RESULT_JSON, answer.clone(), true),
            (
                "the CBOR form as the JSON answer",
                FRAME_RESULT_JSON,
                result,
                false,
            ),
            (
                "the JSON answer as the CBOR form",
                "FrameResult",
                answer,
                false,
            ),
            (
                "a JSON answer without its mask",
                FRAME_RESULT_JSON,
                answer_without_mask,
                false,
            ),
            (
                "the default parameters",
                "Params",
                serde_json::to_value(Params::default()).unwrap(),
                true,
            ),
            (
                "one parameter",
                "Params",
                json!({ "labeling": "basic" }),
                true,
            ),
            (
                "an unknown parameter",
                "Params",
                json!({ "bogus": 1 }),
                false,
            ),
            (
                "an unknown labeling",
                "Params",
                json!({ "labeling": "fancy" }),
                false,
            ),
            (
                "a text patch size",
                "Params",
                json!({ "patch_size": "ten" }),
                false,
            ),
            (
                "an error body",
                "ErrorBody",
                serde_json::to_value(ErrorBody::new("timeout", "too slow")).unwrap(),
                true,
            ),
            (
                "an error without message",
                "ErrorBody",
                json!({ "error": { "code": "timeout" } }),
                false,
            ),
        ];
        for (what, name, value, valid) in cases {
            let errors: Vec<String> = validator(&doc, name)
                .iter_errors(&value)
                .map(|e| e.to_string())
                .collect();
            assert_eq!(
                errors.is_empty(),
                valid,
                "{what} against {name}: {errors:?}"
            );
            if let Some(accepted) = serde_accepts(name, &value) {
                assert_eq!(accepted, valid, "{what}: serde and the schema disagree");
            }
        }
    }

    /// Every `$ref` string in `value`.
    fn refs<'a>(value: &'a Value, out: &mut Vec<&'a str>) {
        match value {
            Value::Object(object) => {
                for (key, value) in object {
                    match (key.as_str(), value) {
                        ("$ref", Value::String(target)) => out.push(target),
                        _ => refs(value, out),
                    }
                }
            }
            Value::Array(items) => items.iter().for_each(|item| refs(item, out)),
            _ => {}
        }
    }

    #[test]
    fn every_ref_resolves_to_a_component_and_components_are_2020_12() {
        let doc = document();
        let mut found = Vec::new();
        refs(&doc, &mut found);
        for name in [
            "Frame",
            "FrameResult",
            FRAME_RESULT_JSON,
            "Params",
            "ErrorBody",
        ] {
            let target = format!("#{COMPONENTS}/{name}");
            assert!(found.contains(&target.as_str()), "no path uses {name}");
        }
        for target in found {
            let pointer = target.strip_prefix('#').unwrap_or(target);
            let name = pointer
                .strip_prefix(COMPONENTS)
                .and_then(|n| n.strip_prefix('/'));
            assert!(
                name.is_some_and(|n| !n.contains('/')),
                "{target} is not a component"
            );
            assert!(doc.pointer(pointer).is_some(), "{target} does not resolve");
        }
        let schemas = doc["components"]["schemas"].as_object().unwrap();
        for name in [
            "Camera",
            "ImageData",
            "FrameImages",
            "ParamValue",
            "Status",
            "Degenerate",
            "DegenerateReason",
            "GroundPlane",
            "LabelCounts",
            "Timings",
            "ErrorDetail",
            "Labeling",
            "Weighting",
            "Kernel",
        ] {
            assert!(schemas.contains_key(name), "{name} is not a component");
        }
        for (name, schema) in schemas {
            if let Err(e) = jsonschema::draft202012::meta::validate(schema) {
                panic!("{name} is not a 2020-12 schema: {e}");
            }
        }
    }

    /// The object schema that `schema` stands for: through a `$ref`, or the `$ref`
    /// branch of an `Option`'s `anyOf`.
    fn object_schema<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
        if let Some(target) = schema["$ref"].as_str() {
            let pointer = target.strip_prefix('#').unwrap();
            return object_schema(doc, doc.pointer(pointer).unwrap());
        }
        if let Some(branches) = schema["anyOf"].as_array() {
            let branch = branches.iter().find(|b| b["type"] != "null").unwrap();
            return object_schema(doc, branch);
        }
        schema
    }

    fn keys(value: &Value) -> Vec<String> {
        let mut keys: Vec<String> = value.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        keys
    }

    #[test]
    fn schemas_describe_every_field_of_the_types() {
        let doc = document();
        let schemas = &doc["components"]["schemas"];
        let value = serde_json::to_value(degenerate_result()).unwrap();
        let described = &schemas["FrameResult"]["properties"];
        assert_eq!(keys(described), keys(&value));
        for nested in [
            "label_counts",
            "timings_ms",
            "ground_plane",
            "frame_plane",
            "degenerate",
            "costmap",
        ] {
            let schema = object_schema(&doc, &described[nested]);
            assert_eq!(
                keys(&schema["properties"]),
                keys(&value[nested]),
                "{nested}"
            );
        }
        let mut answer_keys = keys(&value);
        answer_keys.retain(|k| k != "mask");
        answer_keys.push("mask_png_base64".into());
        answer_keys.sort();
        assert_eq!(keys(&schemas[FRAME_RESULT_JSON]["properties"]), answer_keys);
        let frame = serde_json::to_value(stereo_frame()).unwrap();
        assert_eq!(keys(&schemas["Frame"]["properties"]), keys(&frame));
        // Byte fields are described as bytes, not as the integer arrays of their JSON form.
        let images = schemas["ImageData"]["oneOf"].as_array().unwrap();
        let byte_fields = images
            .iter()
            .map(|variant| &variant["properties"]["data"])
            .chain([&schemas["FrameResult"]["properties"]["mask"]]);
        for field in byte_fields {
            let branches = field["oneOf"].as_array().unwrap();
            assert!(
                branches
                    .iter()
                    .any(|b| b["type"] == "string"
                        && b["description"] == "bytes (a CBOR byte string)"),
                "{field}"
            );
        }
        let params = serde_json::to_value(Params::default()).unwrap();
        let described = &schemas["Params"]["properties"];
        assert_eq!(keys(described), keys(&params));
        for name in Params::NAMES {
            assert_eq!(described[name]["default"], params[name], "{name}");
            assert!(
                described[name]["description"]
                    .as_str()
                    .is_some_and(|d| !d.is_empty()),
                "{name} has no description"
            );
        }
    }
}
