//! Vehicle names: one plain Zenoh key chunk, checked by [`validate_vehicle`].
//!
//! A vehicle's name becomes the `<vehicle>` chunk of `farsight/<vehicle>/...` key
//! expressions, so it must not be able to address other vehicles' keys: no wildcard or
//! special character (`*`, `$`, `?`, `#`), no chunk separator (`/`), not empty, no leading
//! `@` (Zenoh's verbatim chunks, such as `farsight/@servers`), no control character or
//! white space, and at most [`MAX_VEHICLE_LEN`] bytes.

/// Longest vehicle name, in bytes of UTF-8.
pub const MAX_VEHICLE_LEN: usize = 64;

/// Why a vehicle name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VehicleNameError {
    /// The name is empty.
    #[error("the vehicle name is empty")]
    Empty,
    /// The name is longer than [`MAX_VEHICLE_LEN`] bytes.
    #[error("the vehicle name is {0} bytes long, over the limit of {MAX_VEHICLE_LEN}")]
    TooLong(usize),
    /// The name holds a character a plain key chunk may not hold.
    #[error("the vehicle name `{name}` holds {what}, which a vehicle name may not")]
    BadChar {
        /// The name, cut to [`MAX_VEHICLE_LEN`] bytes.
        name: String,
        /// The character, described.
        what: String,
    },
}

/// Checks that `name` is one plain key chunk (see the module doc).
pub fn validate_vehicle(name: &str) -> Result<(), VehicleNameError> {
    if name.is_empty() {
        return Err(VehicleNameError::Empty);
    }
    if name.len() > MAX_VEHICLE_LEN {
        return Err(VehicleNameError::TooLong(name.len()));
    }
    let bad = |what: String| VehicleNameError::BadChar {
        name: name.to_owned(),
        what,
    };
    if name.starts_with('@') {
        return Err(bad("a leading `@`".into()));
    }
    match name
        .chars()
        .find(|c| matches!(c, '*' | '$' | '?' | '#' | '/') || c.is_control() || c.is_whitespace())
    {
        Some(c) if c.is_control() || c.is_whitespace() => {
            Err(bad(format!("the character U+{:04X}", u32::from(c))))
        }
        Some(c) => Err(bad(format!("`{c}`"))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_names_pass() {
        for name in [
            "ugv1",
            "http",
            "ugv-1_lane2",
            "véhicule.7",
            &"x".repeat(MAX_VEHICLE_LEN),
        ] {
            assert_eq!(validate_vehicle(name), Ok(()), "{name}");
        }
    }

    #[test]
    fn wildcards_separators_and_odd_names_are_refused() {
        for name in [
            "*", "**", "ugv$*", "a?b", "a#b", "a/b", "/", "@servers", "a b", "a\nb", "a\u{0}",
        ] {
            assert!(
                matches!(
                    validate_vehicle(name),
                    Err(VehicleNameError::BadChar { .. })
                ),
                "{name:?}"
            );
        }
        assert_eq!(validate_vehicle(""), Err(VehicleNameError::Empty));
        let long = "v".repeat(10_000);
        assert_eq!(
            validate_vehicle(&long),
            Err(VehicleNameError::TooLong(10_000))
        );
        assert!(
            !validate_vehicle(&long)
                .unwrap_err()
                .to_string()
                .contains(&long)
        );
    }
}
