//! Test helper: a serde deserializer that reveals the field names of a derived struct.

use std::fmt;

use serde::de::{self, DeserializeOwned, Visitor};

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

/// Deserializer that only records the field names serde derive declares for a struct.
struct FieldNames;

impl<'de> de::Deserializer<'de> for FieldNames {
    type Error = HelperError;

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, HelperError> {
        Err(HelperError("not a struct".into()))
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        _visitor: V,
    ) -> Result<V::Value, HelperError> {
        Err(HelperError(format!("FIELDS:{}", fields.join(","))))
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        option unit unit_struct newtype_struct seq tuple tuple_struct map enum identifier
        ignored_any
    }
}

/// The field names (in declaration order) of the serde-derived struct `T`.
pub fn serde_field_names<T: DeserializeOwned>() -> Vec<String> {
    match T::deserialize(FieldNames) {
        Err(HelperError(msg)) => match msg.strip_prefix("FIELDS:") {
            Some("") => Vec::new(),
            Some(list) => list.split(',').map(str::to_string).collect(),
            None => panic!("{} is not a struct: {msg}", std::any::type_name::<T>()),
        },
        Ok(_) => panic!("field-name probe unexpectedly produced a value"),
    }
}
