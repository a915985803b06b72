//! Test helper: a serde deserializer that fills any message with distinct non-default values.

use std::fmt;

use serde::de::{self, DeserializeOwned, DeserializeSeed, SeqAccess, Visitor};

/// Error type for the helper deserializers.
#[derive(Debug)]
pub struct HelperError(pub String);

impl fmt::Display for HelperError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for HelperError {}

impl de::Error for HelperError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        HelperError(msg.to_string())
    }
}

/// Deserializer producing sample data: every primitive gets a fresh counter-based value,
/// every sequence gets [`Sampler::SEQ_LEN`] elements, strings are `s<counter>` (with one
/// non-ASCII character to exercise UTF-8 lengths).
pub struct Sampler {
    counter: u32,
}

impl Sampler {
    /// Elements generated for each unbounded/bounded sequence.
    pub const SEQ_LEN: usize = 2;

    fn next(&mut self) -> u32 {
        self.counter += 1;
        self.counter
    }
}

/// A sample value of `T` with non-default, distinct field values.
pub fn sample<T: DeserializeOwned>() -> T {
    match T::deserialize(&mut Sampler { counter: 0 }) {
        Ok(v) => v,
        Err(e) => panic!("sampling {} failed: {e}", std::any::type_name::<T>()),
    }
}

struct SampleSeq<'a> {
    de: &'a mut Sampler,
    remaining: usize,
}

impl<'de> SeqAccess<'de> for SampleSeq<'_> {
    type Error = HelperError;

    fn next_element_seed<S: DeserializeSeed<'de>>(
        &mut self,
        seed: S,
    ) -> Result<Option<S::Value>, HelperError> {
        if self.remaining == 0 {
            return Ok(None);
        }
        self.remaining -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }
}

macro_rules! sample_int {
    ($($method:ident => $visit:ident : $ty:ty),* $(,)?) => {$(
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
            let n = self.next();
            visitor.$visit((n % 100 + 1) as $ty)
        }
    )*};
}

impl<'de> de::Deserializer<'de> for &mut Sampler {
    type Error = HelperError;

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, HelperError> {
        Err(HelperError(
            "sampler cannot produce self-described data".into(),
        ))
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        // Alternate true/false, starting with true so single bools are non-default.
        let n = self.next();
        visitor.visit_bool(n % 2 == 1 || n == 2)
    }

    sample_int! {
        deserialize_i8 => visit_i8: i8,
        deserialize_i16 => visit_i16: i16,
        deserialize_i32 => visit_i32: i32,
        deserialize_i64 => visit_i64: i64,
        deserialize_u8 => visit_u8: u8,
        deserialize_u16 => visit_u16: u16,
        deserialize_u32 => visit_u32: u32,
        deserialize_u64 => visit_u64: u64,
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        let n = self.next();
        visitor.visit_f32(n as f32 * 0.5 + 0.25)
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        let n = self.next();
        visitor.visit_f64(-(n as f64) * 0.125 - 1.0)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        let n = self.next();
        visitor.visit_string(format!("s{n}é"))
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        self.deserialize_string(visitor)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, HelperError> {
        visitor.visit_seq(SampleSeq {
            de: self,
            remaining: Sampler::SEQ_LEN,
        })
    }

    fn deserialize_tuple<V: Visitor<'de>>(
        self,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, HelperError> {
        visitor.visit_seq(SampleSeq {
            de: self,
            remaining: len,
        })
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, HelperError> {
        self.deserialize_tuple(fields.len(), visitor)
    }

    serde::forward_to_deserialize_any! {
        i128 u128 char bytes byte_buf option unit unit_struct newtype_struct tuple_struct map
        enum identifier ignored_any
    }
}
