//! Parameter sections that a table carries at its own level (an actuator's `valve`,
//! `cylinder`, ... beside the bench rig's `load`): one struct for the sections wherever they
//! stand, and unknown keys still refused with the line and the list of valid ones. See
//! [`EmbedsSections`] for why not `serde(flatten)`.

use std::fmt;
use std::marker::PhantomData;

use serde::Deserializer;
use serde::de::value::StrDeserializer;
use serde::de::{DeserializeSeed, MapAccess, Visitor};

/// Parameter sections that a table carries at its own level, beside its own fields: an
/// actuator's `amplifier`, `valve`, `cylinder`, ... sit next to the bench rig's `load` and
/// an excavator cylinder's `base_pin`. See [`EmbedsSections`].
pub trait Sections: Default {
    /// The section names, in field order.
    const SECTIONS: &'static [&'static str];

    /// Reads the value of section `key` (one of [`Self::SECTIONS`]) from `map`.
    fn read_section<'de, A: MapAccess<'de>>(
        &mut self,
        key: &str,
        map: &mut A,
    ) -> Result<(), A::Error>;
}

/// A parameter table made of its own fields and a [`Sections`] set at the same level.
///
/// Why not `#[serde(flatten)]`: flatten buffers the values it has not placed (their lines are
/// lost) and hands every key the table does not know to the flattened struct, so
/// `deny_unknown_fields` cannot refuse a typo with the list of valid fields. Here every key is
/// checked against [`Self::fields`] as it is read, a section's value goes straight to the
/// sections and the rest to the table's derived deserializer, so the errors (and their lines)
/// are those of one derived struct. The table derives its serde impls with
/// `#[serde(remote = "Self")]` and marks its sections field `#[serde(flatten,
/// skip_deserializing)]` (flatten is sound when serialising); `embeds_sections!` (crate
/// internal) writes the rest: `Deserialize` through [`deserialize_embedding`], `Serialize`
/// the derived one, and `Deref` to the sections, so that `params.cylinder` reads as the file
/// does.
pub trait EmbedsSections: Sized {
    /// The sections it carries.
    type Sections: Sections;

    /// The struct's name, for the deserializer.
    const NAME: &'static str;

    /// Every key of the table in field order: its own fields and the sections' names (an
    /// unknown key is refused with this list).
    fn fields() -> &'static [&'static str];

    /// The derived deserializer of the table without its sections.
    fn deserialize_own<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;

    /// Puts the sections read beside the own fields in place.
    fn set_sections(&mut self, sections: Self::Sections);
}

/// Deserialises an [`EmbedsSections`] table from `d`; see there for why.
pub fn deserialize_embedding<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: EmbedsSections,
{
    d.deserialize_struct(T::NAME, T::fields(), EmbeddingVisitor(PhantomData))
}

/// Makes `$table` an [`EmbedsSections`] table whose field `$field: $sections` stands between
/// the own fields `$before` and `$after` (in field order, for the list of valid keys), and
/// gives it the `Deserialize`, `Serialize`, `Deref` and `DerefMut` that go with it. The
/// table derives its serde impls with `#[serde(remote = "Self")]` and marks `$field`
/// `#[serde(flatten, skip_deserializing)]`.
macro_rules! embeds_sections {
    ($table:ident { $($before:literal),*; $field:ident: $sections:ty; $($after:literal),* }) => {
        impl $crate::config::EmbedsSections for $table {
            type Sections = $sections;
            const NAME: &'static str = stringify!($table);

            fn fields() -> &'static [&'static str] {
                static FIELDS: std::sync::OnceLock<Vec<&'static str>> =
                    std::sync::OnceLock::new();
                FIELDS.get_or_init(|| {
                    let sections = <$sections as $crate::config::Sections>::SECTIONS;
                    [&[$($before),*], sections, &[$($after),*]].concat()
                })
            }

            fn deserialize_own<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                // the derived, inherent one (`remote = "Self"`)
                $table::deserialize(d)
            }

            fn set_sections(&mut self, sections: $sections) {
                self.$field = sections;
            }
        }

        impl<'de> serde::Deserialize<'de> for $table {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                $crate::config::deserialize_embedding(d)
            }
        }

        impl serde::Serialize for $table {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                $table::serialize(self, s)
            }
        }

        impl std::ops::Deref for $table {
            type Target = $sections;

            fn deref(&self) -> &$sections {
                &self.$field
            }
        }

        impl std::ops::DerefMut for $table {
            fn deref_mut(&mut self) -> &mut $sections {
                &mut self.$field
            }
        }
    };
}
pub(crate) use embeds_sections;

struct EmbeddingVisitor<T>(PhantomData<T>);

impl<'de, T: EmbedsSections> Visitor<'de> for EmbeddingVisitor<T> {
    type Value = T;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "struct {}", T::NAME)
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
        let mut sections = T::Sections::default();
        let mut table = T::deserialize_own(OwnFields::<A, T::Sections> {
            map,
            sections: &mut sections,
            fields: T::fields(),
        })?;
        table.set_sections(sections);
        Ok(table)
    }
}

/// The table's map as its derived deserializer sees it: the sections' keys taken out.
struct OwnFields<'s, A, S> {
    map: A,
    sections: &'s mut S,
    fields: &'static [&'static str],
}

impl<'de, A: MapAccess<'de>, S: Sections> Deserializer<'de> for OwnFields<'_, A, S> {
    type Error = A::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, A::Error> {
        visitor.visit_map(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        option unit unit_struct newtype_struct seq tuple tuple_struct map struct enum
        identifier ignored_any
    }
}

impl<'de, A: MapAccess<'de>, S: Sections> MapAccess<'de> for OwnFields<'_, A, S> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        // the key is checked while the deserializer reads it, so the error carries its line
        while let Some(key) = self.map.next_key_seed(KnownField(self.fields))? {
            if !S::SECTIONS.contains(&key) {
                return seed.deserialize(StrDeserializer::new(key)).map(Some);
            }
            self.sections.read_section(key, &mut self.map)?;
        }
        Ok(None)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

/// A key that must be one of the fields: the field's name, or serde's "unknown field"
/// error listing them all.
struct KnownField(&'static [&'static str]);

impl<'de> DeserializeSeed<'de> for KnownField {
    type Value = &'static str;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<&'static str, D::Error> {
        d.deserialize_identifier(self)
    }
}

impl Visitor<'_> for KnownField {
    type Value = &'static str;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("field identifier")
    }

    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<&'static str, E> {
        self.0
            .iter()
            .find(|f| **f == v)
            .copied()
            .ok_or_else(|| E::unknown_field(v, self.0))
    }
}
