//! Integer fields of JSON bodies read the way JSON Schema counts integers: any number with a zero
//! fractional part (`1`, `1.0`, `1e2`), so a client whose JSON library writes every number as a
//! float (and a validator that follows the published schema) is not refused. A fraction, or a
//! value outside the field's range, is still an error naming the field.

use serde::de::{Error, Visitor};
use serde::{Deserialize, Deserializer};

/// A number as a person reads it in a message: `1.5`, `1e300` (not 301 digits).
fn short(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// An integer of type `T` from a JSON integer or an integral float.
pub fn integral<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: TryFrom<i64> + TryFrom<u64>,
{
    struct V<T>(std::marker::PhantomData<T>);
    impl<T: TryFrom<i64> + TryFrom<u64>> Visitor<'_> for V<T> {
        type Value = T;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an integer in range")
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<T, E> {
            T::try_from(v).map_err(|_| E::custom(format!("{v} is out of range")))
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<T, E> {
            T::try_from(v).map_err(|_| E::custom(format!("{v} is out of range")))
        }
        fn visit_f64<E: Error>(self, v: f64) -> Result<T, E> {
            // Exactly representable integers only (|v| < 2^63), no fraction.
            if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.2e18 {
                self.visit_i64(v as i64)
            } else {
                Err(E::custom(format!("{} is not an integer", short(v))))
            }
        }
    }
    d.deserialize_any(V(std::marker::PhantomData))
}

/// An integer read by [`integral`], for use inside containers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Integral<T>(pub T);

impl<'de, T: TryFrom<i64> + TryFrom<u64>> Deserialize<'de> for Integral<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        integral(d).map(Integral)
    }
}

/// Triangles as vertex-index triples, each index read by [`integral`].
pub fn integral_triples<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[usize; 3]>, D::Error> {
    let v: Vec<[Integral<usize>; 3]> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|t| t.map(|i| i.0)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct Body {
        #[serde(deserialize_with = "integral")]
        stage: u32,
        #[serde(default, deserialize_with = "integral")]
        priority: i64,
    }

    fn parse(s: &str) -> Result<Body, String> {
        serde_json::from_str(s).map_err(|e| e.to_string())
    }

    #[test]
    fn triangle_indices_may_be_integral_floats() {
        #[derive(serde::Deserialize)]
        struct M {
            #[serde(deserialize_with = "integral_triples")]
            triangles: Vec<[usize; 3]>,
        }
        let m: M = serde_json::from_str(r#"{"triangles": [[0, 1.0, 2e0], [2, 3, 0]]}"#).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [2, 3, 0]]);
        let e = serde_json::from_str::<M>(r#"{"triangles": [[0, 1.5, 2]]}"#)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("1.5 is not an integer"), "{e}");
        assert!(serde_json::from_str::<M>(r#"{"triangles": [[0, 1]]}"#).is_err());
    }

    #[test]
    fn integral_floats_are_integers_and_fractions_are_not() {
        let b = parse(r#"{"stage": 2.0, "priority": -5.0}"#).unwrap();
        assert_eq!((b.stage, b.priority), (2, -5));
        let b = parse(r#"{"stage": 3, "priority": 1e2}"#).unwrap();
        assert_eq!((b.stage, b.priority), (3, 100));
        assert_eq!(parse(r#"{"stage": 0}"#).unwrap().priority, 0);
        for (bad, why) in [
            (r#"{"stage": 1.5}"#, "1.5 is not an integer"),
            (r#"{"stage": -1}"#, "-1 is out of range"),
            (r#"{"stage": 4294967296}"#, "4294967296 is out of range"),
            (r#"{"stage": 1e300}"#, "is not an integer"),
            (r#"{"stage": "1"}"#, "an integer in range"),
        ] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
