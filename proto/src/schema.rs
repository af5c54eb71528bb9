//! JSON Schema pieces the `schemars` derive cannot infer (feature `schema`).

use schemars::{Schema, SchemaGenerator, json_schema};

/// The schema of a `#[serde(with = "serde_bytes")]` field.
///
/// Such a field is a CBOR byte string (major type 2) on the wire, which JSON Schema has
/// no type for; the OpenAPI 3.1 way to write binary data is a string without
/// `contentEncoding`, so that is the first branch. The same value rendered as JSON by
/// serde_json is an array of integers 0..=255, so that is the second: a serialised
/// type checked against its schema as JSON validates, and the schema does not claim a
/// text form (base64, hex) that farsight never writes. The two branches are disjoint.
///
/// Every such field needs `schemars(schema_with = "crate::schema::bytes")` beside its
/// `serde(with = "serde_bytes")`: without it schemars reads the serde attribute as a
/// type name and the crate does not build, so no byte field goes undescribed.
pub(crate) fn bytes(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "oneOf": [
            {
                "type": "string",
                "contentMediaType": "application/octet-stream",
                "description": "bytes (a CBOR byte string)"
            },
            {
                "type": "array",
                "items": { "type": "integer", "minimum": 0, "maximum": 255 },
                "description": "the same bytes as serde_json writes them"
            }
        ]
    })
}

/// The schema of [`crate::Costmap::data`]: int8 cells as a CBOR byte string, or the same
/// cells as the JSON array of integers that JSON answers carry (`-1` unknown, `0..=100`
/// cost).
pub(crate) fn int8_cells(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "oneOf": [
            {
                "type": "string",
                "contentMediaType": "application/octet-stream",
                "description": "int8 cells as bytes (a CBOR byte string, two's complement)"
            },
            {
                "type": "array",
                "items": { "type": "integer", "minimum": -1, "maximum": 100 },
                "description": "the cells as JSON answers carry them"
            }
        ]
    })
}
