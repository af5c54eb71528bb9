//! The `zenoh_vehicles` filter: which vehicles a server takes, as one key-expression
//! chunk matched against vehicle names. A leaf: the configuration parses it and the
//! fleet ([`super::fleet`]) applies it, and it uses neither.

use zenoh::key_expr::OwnedKeyExpr;

/// Checks and canonizes a `zenoh_vehicles` expression: one key-expression chunk
/// matched against the vehicle name. A `*` inside a chunk is read as Zenoh's `$*` (any
/// characters), so `ugv-north-*` means what it looks like; a lone `*` is every vehicle.
pub fn vehicles_filter(expr: &str) -> Result<OwnedKeyExpr, String> {
    let expr = expr.trim();
    if expr.contains('/') || expr == "**" {
        return Err(format!(
            "zenoh_vehicles `{expr}`: one chunk only (it matches the vehicle name)"
        ));
    }
    let zenoh_expr = if expr == "*" {
        expr.to_owned()
    } else {
        expr.replace("$*", "*").replace('*', "$*")
    };
    OwnedKeyExpr::autocanonize(zenoh_expr)
        .map_err(|e| format!("zenoh_vehicles `{expr}`: not a key expression: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stars_inside_a_chunk_match_any_characters_and_only_one_chunk_is_taken() {
        assert_eq!(
            vehicles_filter("ugv-north-*").unwrap().as_str(),
            "ugv-north-$*"
        );
        assert_eq!(
            vehicles_filter(" ugv-north-$* ").unwrap().as_str(),
            "ugv-north-$*"
        );
        assert_eq!(vehicles_filter("*").unwrap().as_str(), "*");
        assert!(vehicles_filter("a/b").is_err());
        assert!(vehicles_filter("**").is_err());
        assert!(vehicles_filter("a#b").is_err());
    }
}
