//! Whole numbers as JSON Schema sees them: `type: integer` is any number with
//! no fractional part, so `180`, `180.0` and `1e2` are the same integer and
//! `1.5` is not one. serde's `u64` takes only the first spelling; these
//! `deserialize_with` helpers take all three and say "a whole number"
//! otherwise. Used by objective files and by the HTTP API's bodies.

use std::fmt;

use serde::Deserializer;
use serde::de::{self, Visitor};

/// 2^64: the first whole number a `u64` cannot hold (exact as an `f64`).
const TWO_POW_64: f64 = 18_446_744_073_709_551_616.0;

/// Whole numbers from `min` to `max`; a number outside is named with the
/// range, so that a budget of `1e30` is told the budget's range, not the
/// type's.
struct WholeVisitor {
    min: u64,
    max: u64,
}

/// Any `u64`.
const ANY: WholeVisitor = WholeVisitor {
    min: 0,
    max: u64::MAX,
};

impl WholeVisitor {
    fn check<E: de::Error>(&self, v: u64) -> Result<u64, E> {
        if (self.min..=self.max).contains(&v) {
            Ok(v)
        } else {
            Err(self.outside(v))
        }
    }

    fn outside<E: de::Error>(&self, v: impl fmt::Display) -> E {
        E::custom(format!(
            "is {v}, must be a whole number from {} to {}",
            self.min, self.max
        ))
    }
}

impl Visitor<'_> for WholeVisitor {
    type Value = u64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a whole number from {} to {}", self.min, self.max)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<u64, E> {
        self.check(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<u64, E> {
        match u64::try_from(v) {
            Ok(v) => self.check(v),
            Err(_) => Err(self.outside(v)),
        }
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<u64, E> {
        if v.is_finite() && v.fract() == 0.0 && (0.0..TWO_POW_64).contains(&v) {
            // Exact: a whole f64 below 2^64 converts without rounding.
            self.check(v as u64)
        } else {
            Err(self.outside(v))
        }
    }
}

/// A `u64` written as any whole JSON number.
pub fn u64<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    d.deserialize_any(ANY)
}

/// A whole JSON number from `min` to `max`, as a `usize` (for a
/// `deserialize_with` of one's own that fixes the range).
pub fn usize_in<'de, D: Deserializer<'de>>(
    d: D,
    min: usize,
    max: usize,
) -> Result<usize, D::Error> {
    let range = WholeVisitor {
        min: min as u64,
        max: max as u64,
    };
    let v = d.deserialize_any(range)?;
    // In range, so at most `max`: a usize.
    Ok(v as usize)
}

/// An optional `u64` (with `#[serde(default)]`): absent or `null` is `None`.
pub fn opt_u64<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u64>, D::Error> {
    struct OptVisitor;
    impl<'de> Visitor<'de> for OptVisitor {
        type Value = Option<u64>;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            ANY.expecting(f)
        }
        fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            u64(d).map(Some)
        }
    }
    d.deserialize_option(OptVisitor)
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    struct T {
        #[serde(deserialize_with = "super::u64")]
        n: u64,
        #[serde(default, deserialize_with = "super::opt_u64")]
        o: Option<u64>,
    }

    #[derive(Debug, Deserialize)]
    struct Bounded {
        #[serde(deserialize_with = "one_to_ten")]
        b: usize,
    }

    fn one_to_ten<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        super::usize_in(d, 1, 10)
    }

    #[test]
    fn a_range_is_named_for_any_number_outside_it() {
        let b = |text: &str| serde_json::from_str::<Bounded>(text).map_err(|e| e.to_string());
        assert_eq!(b(r#"{"b": 10.0}"#).unwrap().b, 10);
        assert_eq!(b(r#"{"b": 1}"#).unwrap().b, 1);
        for (text, shown) in [
            (r#"{"b": 0}"#, "is 0,"),
            (r#"{"b": 11}"#, "is 11,"),
            (r#"{"b": -3}"#, "is -3,"),
            (r#"{"b": 1e30}"#, "is 1000000000000000000000000000000,"),
            (r#"{"b": 2.5}"#, "is 2.5,"),
        ] {
            let e = b(text).unwrap_err();
            assert!(
                e.contains(shown) && e.contains("must be a whole number from 1 to 10"),
                "{text}: {e}"
            );
        }
    }

    fn parse(text: &str) -> Result<T, String> {
        serde_json::from_str::<T>(text).map_err(|e| e.to_string())
    }

    #[test]
    fn any_spelling_of_a_whole_number() {
        for text in [
            r#"{"n": 180}"#,
            r#"{"n": 180.0}"#,
            r#"{"n": 1.8e2}"#,
            r#"{"n": 18000e-2}"#,
        ] {
            assert_eq!(parse(text).unwrap().n, 180, "{text}");
        }
        assert_eq!(parse(r#"{"n": 1e2, "o": 7.0}"#).unwrap().o, Some(7));
        assert_eq!(parse(r#"{"n": 1, "o": null}"#).unwrap().o, None);
        assert_eq!(parse(r#"{"n": 1}"#).unwrap().o, None);
        assert_eq!(parse(r#"{"n": 18446744073709551615}"#).unwrap().n, u64::MAX);
    }

    #[test]
    fn fractions_negatives_and_other_types_are_not() {
        for text in [
            r#"{"n": 1.5}"#,
            r#"{"n": -1}"#,
            r#"{"n": -1.0}"#,
            r#"{"n": 1e20}"#,
            r#"{"n": "3"}"#,
            r#"{"n": 1, "o": 0.25}"#,
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains("a whole number"), "{text}: {e}");
        }
    }
}
