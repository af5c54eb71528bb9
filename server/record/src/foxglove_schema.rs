//! JSON Schemas as Foxglove reads them. Foxglove's JSON-Schema reader (the one that
//! turns an MCAP channel's `jsonschema` into the fields its panels offer) takes one
//! `type` per field and object `properties`, and refuses `$ref` and alternatives
//! (`anyOf`, `oneOf` of anything but numeric constants): a recording whose figures
//! schema came straight from `schemars` (definitions behind `$ref`, every `Option` an
//! `anyOf` with `null`) was not loadable. [`for_foxglove`] rewrites a schema into that
//! subset with the same fields.

use serde_json::{Map, Value};

/// Deepest chain of `$ref`s followed (a recursive type stops there as a bare object).
const MAX_DEPTH: usize = 16;

/// `schema` with every `$ref` replaced by its definition (the definitions dropped), each
/// `allOf` merged into its parent, and each `anyOf` / `oneOf` replaced by one schema of
/// a single type: the alternatives' first type other than `null` (an optional field is
/// one that is not `required`), their properties merged (each optional), their
/// constants and enums as one `enum`.
pub fn for_foxglove(schema: &Value) -> Value {
    let definitions = ["$defs", "definitions"]
        .iter()
        .filter_map(|key| schema.get(*key).and_then(Value::as_object))
        .flat_map(|defs| defs.iter().map(|(k, v)| (k.clone(), v.clone())))
        .collect::<Map<String, Value>>();
    let mut out = inline(schema, &definitions, 0);
    if let Value::Object(map) = &mut out {
        map.remove("$schema");
    }
    out
}

fn inline(value: &Value, definitions: &Map<String, Value>, depth: usize) -> Value {
    match value {
        Value::Array(items) => Value::Array(
            items
                .iter()
                .map(|item| inline(item, definitions, depth))
                .collect(),
        ),
        Value::Object(map) => Value::Object(inline_object(map, definitions, depth)),
        other => other.clone(),
    }
}

fn inline_object(
    map: &Map<String, Value>,
    definitions: &Map<String, Value>,
    depth: usize,
) -> Map<String, Value> {
    let mut out = Map::new();
    if let Some(reference) = map.get("$ref").and_then(Value::as_str) {
        let name = reference.rsplit('/').next().unwrap_or(reference);
        match definitions.get(name) {
            Some(Value::Object(target)) if depth < MAX_DEPTH => {
                out = inline_object(target, definitions, depth + 1);
            }
            _ => {
                out.insert("type".into(), "object".into());
            }
        }
    }
    for (key, value) in map {
        match key.as_str() {
            "$ref" | "$defs" | "definitions" | "anyOf" | "oneOf" | "allOf" => {}
            _ => {
                out.insert(key.clone(), inline(value, definitions, depth));
            }
        }
    }
    if let Some(Value::Array(all)) = map.get("allOf") {
        for part in all {
            if let Value::Object(part) = inline(part, definitions, depth) {
                merge(&mut out, part);
            }
        }
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(Value::Array(alternatives)) = map.get(key) {
            let alternatives: Vec<Value> = alternatives
                .iter()
                .map(|a| inline(a, definitions, depth))
                .collect();
            merge(&mut out, union(&alternatives));
        }
    }
    // One type per field: `["number", "null"]` becomes `number`.
    if let Some(Value::Array(types)) = out.get("type") {
        let first = types
            .iter()
            .find(|t| t.as_str() != Some("null"))
            .or(types.first())
            .cloned();
        match first {
            Some(first) => out.insert("type".into(), first),
            None => out.remove("type"),
        };
    }
    out
}

/// Adds `from`'s keys to `into` (properties merged, `into` keeps what it has).
fn merge(into: &mut Map<String, Value>, from: Map<String, Value>) {
    for (key, value) in from {
        match (into.get_mut(&key), value) {
            (Some(Value::Object(mine)), Value::Object(theirs)) if key == "properties" => {
                for (name, schema) in theirs {
                    mine.entry(name).or_insert(schema);
                }
            }
            (Some(_), _) => {}
            (None, value) => {
                into.insert(key, value);
            }
        }
    }
}

/// One schema standing for all of `alternatives` (already inlined).
fn union(alternatives: &[Value]) -> Map<String, Value> {
    let mut out = Map::new();
    let mut types: Vec<Value> = Vec::new();
    let mut enums: Vec<Value> = Vec::new();
    let mut properties = Map::new();
    for alternative in alternatives.iter().filter_map(Value::as_object) {
        match alternative.get("type") {
            Some(Value::Array(many)) => types.extend(many.iter().cloned()),
            Some(one) => types.push(one.clone()),
            None => {}
        }
        if let Some(constant) = alternative.get("const") {
            enums.push(constant.clone());
        }
        if let Some(Value::Array(values)) = alternative.get("enum") {
            enums.extend(values.iter().cloned());
        }
        if let Some(Value::Object(more)) = alternative.get("properties") {
            for (name, schema) in more {
                properties.entry(name.clone()).or_insert(schema.clone());
            }
        }
        for (key, value) in alternative {
            if !matches!(
                key.as_str(),
                "type" | "const" | "enum" | "properties" | "required" | "description" | "title"
            ) {
                out.entry(key.clone()).or_insert(value.clone());
            }
        }
    }
    let chosen = types
        .iter()
        .find(|t| t.as_str() != Some("null"))
        .or(types.first())
        .cloned()
        .or_else(|| (!properties.is_empty()).then(|| "object".into()));
    if let Some(chosen) = chosen {
        out.insert("type".into(), chosen);
    }
    if !properties.is_empty() {
        out.insert("properties".into(), Value::Object(properties));
    }
    enums.dedup();
    if !enums.is_empty() {
        out.insert("enum".into(), Value::Array(enums));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use farsight_core::render::Figures;
    use farsight_proto::{Degenerate, DegenerateReason, LabelCounts, Status, Timings};
    use serde_json::json;

    /// Every keyword Foxglove's reader refuses, and every `type` that is not one string.
    fn unreadable(schema: &Value, path: &str, found: &mut Vec<String>) {
        match schema {
            Value::Object(map) => {
                for (key, value) in map {
                    let here = format!("{path}/{key}");
                    if ["$ref", "anyOf", "oneOf", "allOf", "$defs", "definitions"]
                        .contains(&key.as_str())
                    {
                        found.push(here.clone());
                    }
                    if key == "type" && !value.is_string() {
                        found.push(format!("{here} = {value}"));
                    }
                    unreadable(value, &here, found);
                }
            }
            Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    unreadable(item, &format!("{path}/{i}"), found);
                }
            }
            _ => {}
        }
    }

    /// Whether `message` is described by `schema`: every field of every object is one of
    /// its properties, of the type it names.
    fn describes(schema: &Value, message: &Value, path: &str, wrong: &mut Vec<String>) {
        let kind = schema.get("type").and_then(Value::as_str);
        let fits = match (kind, message) {
            (_, Value::Null) => true,
            (Some("object"), Value::Object(_)) | (Some("array"), Value::Array(_)) => true,
            (Some("string"), Value::String(_)) | (Some("boolean"), Value::Bool(_)) => true,
            (Some("integer"), Value::Number(n)) => n.is_i64() || n.is_u64(),
            (Some("number"), Value::Number(_)) => true,
            _ => false,
        };
        if !fits {
            wrong.push(format!("{path}: {message} is no {kind:?}"));
            return;
        }
        match message {
            Value::Object(fields) => {
                for (name, value) in fields {
                    match schema.get("properties").and_then(|p| p.get(name)) {
                        Some(field) => describes(field, value, &format!("{path}/{name}"), wrong),
                        None => wrong.push(format!("{path}/{name}: not in the schema")),
                    }
                }
            }
            Value::Array(items) => {
                if let Some(item_schema) = schema.get("items") {
                    for (i, item) in items.iter().enumerate() {
                        describes(item_schema, item, &format!("{path}/{i}"), wrong);
                    }
                }
            }
            _ => {}
        }
    }

    /// Issue 23: the figures schema went into recordings as `schemars` wrote it, with
    /// `$ref`s to its definitions and an `anyOf` for every `Option`, which Foxglove does
    /// not load. Now it has neither, and still describes a figures message, degenerate
    /// frames included.
    #[test]
    fn the_figures_schema_is_one_foxglove_reads_and_describes_the_figures() {
        let raw = serde_json::to_value(schemars::schema_for!(Figures)).unwrap();
        let mut found = Vec::new();
        unreadable(&raw, "", &mut found);
        assert!(!found.is_empty(), "schemars' schema has $ref or anyOf");
        let schema = for_foxglove(&raw);
        let mut found = Vec::new();
        unreadable(&schema, "", &mut found);
        assert!(found.is_empty(), "{found:#?}\n{schema:#}");
        let degenerate = Figures {
            vehicle: "ugv1".into(),
            seq: 3,
            timestamp_ns: 1_700_000_000_123_456_789,
            status: Status::Degenerate,
            degenerate: Some(Degenerate {
                reason: DegenerateReason::OneClass,
                message: "one class".into(),
            }),
            width: 640,
            height: 480,
            support_vectors: 0,
            feature_names: vec!["hue".into()],
            feature_weights: vec![0.5],
            timings_ms: Timings::default(),
            skipped_frames: 1,
            label_counts: LabelCounts::default(),
            camera_height_m: Some(1.65),
        };
        let ok = Figures {
            status: Status::Ok,
            degenerate: None,
            camera_height_m: None,
            ..degenerate.clone()
        };
        for figures in [degenerate, ok] {
            let message = serde_json::to_value(&figures).unwrap();
            let mut wrong = Vec::new();
            describes(&schema, &message, "", &mut wrong);
            assert!(wrong.is_empty(), "{wrong:#?}\n{schema:#}");
        }
        assert_eq!(
            schema["properties"]["degenerate"]["properties"]["reason"]["type"],
            "string"
        );
    }

    #[test]
    fn references_are_inlined_and_alternatives_merged() {
        let schema = json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "type": "object",
            "properties": {
                "a": { "$ref": "#/$defs/A", "description": "an A" },
                "n": { "type": ["number", "null"] },
                "e": { "oneOf": [{ "const": "x", "type": "string" }, { "const": "y", "type": "string" }] },
                "o": { "anyOf": [{ "$ref": "#/$defs/A" }, { "type": "null" }] },
            },
            "$defs": { "A": { "type": "object", "properties": { "k": { "type": "integer" } } } },
        });
        let flat = for_foxglove(&schema);
        assert_eq!(
            flat,
            json!({
                "type": "object",
                "properties": {
                    "a": { "type": "object", "properties": { "k": { "type": "integer" } }, "description": "an A" },
                    "n": { "type": "number" },
                    "e": { "type": "string", "enum": ["x", "y"] },
                    "o": { "type": "object", "properties": { "k": { "type": "integer" } } },
                },
            })
        );
    }
}
