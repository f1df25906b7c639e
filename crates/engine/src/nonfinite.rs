//! serde for f64 figures that may be NaN or infinite (issue 24, item 6): summaries and reports
//! are written whatever a run produced, and read back by `fuzzyloop run`. JSON has no NaN or
//! infinity and serde_json writes them as `null`, which it then refuses to read into an f64:
//! a run with an overflowing state lost its report that way. With these, a finite value is a
//! number, NaN is the string "NaN", ±∞ the strings "inf" / "-inf"; reading accepts a number,
//! those strings and `null` (files of earlier builds: read as NaN).
//!
//! Use as `#[serde(with = "fuzzyloop_engine::nonfinite")]` on an f64, `…::nonfinite::vec` on a
//! `Vec<f64>`, `…::nonfinite::pair` on an `(f64, f64)`, `…::nonfinite::option` on an
//! `Option<f64>`.

use serde::de::{self, Deserializer, Visitor};
use serde::ser::{SerializeSeq, SerializeTuple, Serializer};
use serde::{Deserialize, Serialize};

/// An f64 as [the module](self) writes and reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lenient(pub f64);

impl Serialize for Lenient {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

struct LenientVisitor;

impl<'de> Visitor<'de> for LenientVisitor {
    type Value = Lenient;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a number, \"NaN\", \"inf\", \"-inf\" or null")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Lenient, E> {
        Ok(Lenient(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Lenient, E> {
        Ok(Lenient(v as f64))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Lenient, E> {
        Ok(Lenient(v as f64))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Lenient, E> {
        Ok(Lenient(f64::NAN))
    }
    fn visit_none<E: de::Error>(self) -> Result<Lenient, E> {
        Ok(Lenient(f64::NAN))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Lenient, E> {
        match v {
            "NaN" | "nan" => Ok(Lenient(f64::NAN)),
            "inf" | "+inf" | "Infinity" => Ok(Lenient(f64::INFINITY)),
            "-inf" | "-Infinity" => Ok(Lenient(f64::NEG_INFINITY)),
            other => other
                .parse::<f64>()
                .map(Lenient)
                .map_err(|_| E::invalid_value(de::Unexpected::Str(other), &self)),
        }
    }
}

impl<'de> Deserialize<'de> for Lenient {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(LenientVisitor)
    }
}

/// An f64 field.
pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    Lenient(*v).serialize(s)
}

/// An f64 field.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Lenient::deserialize(d).map(|l| l.0)
}

/// A `Vec<f64>` field.
pub mod vec {
    use super::*;
    /// Write.
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for x in v {
            seq.serialize_element(&Lenient(*x))?;
        }
        seq.end()
    }
    /// Read.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Lenient>::deserialize(d).map(|v| v.into_iter().map(|l| l.0).collect())
    }
}

/// An `(f64, f64)` field.
pub mod pair {
    use super::*;
    /// Write.
    pub fn serialize<S: Serializer>(v: &(f64, f64), s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(2)?;
        t.serialize_element(&Lenient(v.0))?;
        t.serialize_element(&Lenient(v.1))?;
        t.end()
    }
    /// Read.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<(f64, f64), D::Error> {
        <(Lenient, Lenient)>::deserialize(d).map(|(a, b)| (a.0, b.0))
    }
}

/// An `Option<f64>` field: `None` is `null`, as before; a NaN is "NaN".
pub mod option {
    use super::*;
    /// Write.
    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => Lenient(*x).serialize(s),
            None => s.serialize_none(),
        }
    }
    /// Read (null is None).
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<Lenient>::deserialize(d).map(|o| o.map(|l| l.0))
    }
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize, Debug)]
    struct S {
        #[serde(with = "super")]
        a: f64,
        #[serde(with = "super::vec")]
        v: Vec<f64>,
        #[serde(with = "super::pair")]
        p: (f64, f64),
        #[serde(with = "super::option", default)]
        o: Option<f64>,
    }

    #[test]
    fn non_finite_values_round_trip_and_null_is_read() {
        let s = S {
            a: f64::NAN,
            v: vec![1.5, f64::INFINITY, f64::NEG_INFINITY],
            p: (f64::NAN, 2.0),
            o: Some(f64::INFINITY),
        };
        let j = serde_json::to_string(&s).unwrap();
        assert_eq!(
            j,
            r#"{"a":"NaN","v":[1.5,"inf","-inf"],"p":["NaN",2.0],"o":"inf"}"#
        );
        let back: S = serde_json::from_str(&j).unwrap();
        assert!(back.a.is_nan() && back.p.0.is_nan());
        assert_eq!(back.v[1], f64::INFINITY);
        assert_eq!(back.o, Some(f64::INFINITY));
        let old: S =
            serde_json::from_str(r#"{"a":null,"v":[null,3],"p":[1,null],"o":null}"#).unwrap();
        assert!(old.a.is_nan() && old.v[0].is_nan() && old.p.1.is_nan());
        assert_eq!(old.o, None);
    }
}
