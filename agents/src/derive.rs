//! What a model need not write by hand: a record's columns and values ([`crate::record!`]),
//! a packet body of numbers ([`crate::body!`]) and the checks of its own table's values
//! ([`Checks`]).
//!
//! ```
//! agents::record! {
//!     /// One sample of one oscillator.
//!     pub struct PhaseRecord {
//!         pub phase: f64,
//!         pub input: f64,
//!         pub heard: u32,
//!         pub safe_stop: bool,
//!     }
//! }
//! agents::body! {
//!     /// The oscillator's phase and frequency at its sample.
//!     layout = "example.phase.v1";
//!     pub struct PhaseBody {
//!         pub phase: f64,
//!         pub frequency: f64,
//!     }
//! }
//! use agents::agent::{Body, Record};
//! assert_eq!(PhaseRecord::COLUMNS, ["phase", "input", "heard", "safe_stop"]);
//! let nan = PhaseBody { phase: f64::NAN, frequency: 1.0 };
//! assert!(nan.check().is_err());
//! assert!(PhaseBody::zeroed().check().is_ok());
//! ```

use std::fmt;
use std::ops::RangeBounds;

use crate::agent::Value;

/// A field of a [`crate::record!`] record: one column's value.
pub trait Column {
    fn value(&self) -> Value;
}

macro_rules! int_columns {
    ($($t:ty),*) => {$(
        impl Column for $t {
            fn value(&self) -> Value {
                Value::Int(*self as i64)
            }
        }
    )*};
}
int_columns!(i64, i32, u64, u32, u16, u8, usize);

impl Column for f64 {
    fn value(&self) -> Value {
        Value::Float(*self)
    }
}

impl Column for f32 {
    fn value(&self) -> Value {
        Value::Float(f64::from(*self))
    }
}

impl Column for bool {
    fn value(&self) -> Value {
        Value::Bool(*self)
    }
}

/// A field of a [`crate::body!`] body: a plain number, every bit pattern of which is a
/// value, with no padding inside.
///
/// # Safety
/// Implementors hold no pointers and no padding, and every bit pattern is a value.
pub unsafe trait BodyField: Copy {
    /// Whether the value is a number a receiver may use (finite, for floats).
    fn usable(&self) -> bool;
}

// SAFETY: plain numbers; every bit pattern is a value, no padding.
unsafe impl BodyField for f64 {
    fn usable(&self) -> bool {
        self.is_finite()
    }
}

macro_rules! int_body_fields {
    ($($t:ty),*) => {$(
        // SAFETY: plain integers; every bit pattern is a value, no padding.
        unsafe impl BodyField for $t {
            fn usable(&self) -> bool {
                true
            }
        }
    )*};
}
int_body_fields!(i64, u64);

// SAFETY: a body (a state declared with [`crate::body!`], say) keeps the same promises.
unsafe impl<B: crate::agent::Body> BodyField for B {
    fn usable(&self) -> bool {
        self.check().is_ok()
    }
}

// SAFETY: an array of fields without padding has none either.
unsafe impl<T: BodyField, const N: usize> BodyField for [T; N] {
    fn usable(&self) -> bool {
        self.iter().all(BodyField::usable)
    }
}

/// Declares a per-sample record and its [`crate::agent::Record`]: one column per field,
/// named as the field, in their order (numbers, `bool` as 0/1).
#[macro_export]
macro_rules! record {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $( $(#[$fmeta:meta])* $fvis:vis $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq)]
        $vis struct $name {
            $( $(#[$fmeta])* $fvis $field: $ty, )*
        }

        impl $crate::agent::Record for $name {
            const COLUMNS: &'static [&'static str] = &[$(stringify!($field)),*];

            fn values(&self, out: &mut impl FnMut($crate::agent::Value)) {
                $( out($crate::derive::Column::value(&self.$field)); )*
            }
        }
    };
}

/// Declares a packet body of numbers (`f64`, `i64`, `u64`, arrays of them, and other such
/// bodies, e.g. the model's state declared with this macro too) and its
/// [`crate::agent::Body`]: `#[repr(C)]`, zeroed as all zeros, checked that every float
/// is finite (the error names the field). The compiler refuses a body with padding.
#[macro_export]
macro_rules! body {
    (
        $(#[$meta:meta])*
        layout = $layout:expr;
        $vis:vis struct $name:ident {
            $( $(#[$fmeta:meta])* $fvis:vis $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, PartialEq)]
        $vis struct $name {
            $( $(#[$fmeta])* $fvis $field: $ty, )*
        }

        // No padding: the fields fill the struct.
        const _: () = assert!(
            ::std::mem::size_of::<$name>() == 0 $(+ ::std::mem::size_of::<$ty>())*,
            "a body's fields must leave no padding"
        );

        // SAFETY: `#[repr(C)]`, every field a `BodyField` (plain numbers, every bit pattern
        // a value, no pointers), and no padding between them (asserted above).
        unsafe impl $crate::agent::Body for $name {
            const LAYOUT: &'static str = $layout;

            fn zeroed() -> Self {
                // SAFETY: every bit pattern of every field is a value.
                unsafe { ::std::mem::zeroed() }
            }

            fn check(&self) -> Result<(), $crate::agent::BodyError> {
                $(
                    if !$crate::derive::BodyField::usable(&self.$field) {
                        return Err($crate::agent::BodyError::NotFinite {
                            field: stringify!($field),
                        });
                    }
                )*
                Ok(())
            }
        }
    };
}

/// Fields of a struct with their names, `[("a", s.a), ("b", s.b)]` for `fields!(s, a, b)`:
/// the values to check with [`Checks`], each named by the field it is read from.
///
/// ```
/// struct Table {
///     gain: f64,
///     lag_s: f64,
/// }
/// let t = Table { gain: 0.5, lag_s: 0.1 };
/// assert_eq!(agents::fields!(t, gain, lag_s), [("gain", 0.5), ("lag_s", 0.1)]);
/// ```
#[macro_export]
macro_rules! fields {
    ($s:expr, $($field:ident),+ $(,)?) => {{
        let s = &$s;
        [$((stringify!($field), s.$field)),+]
    }};
}

/// A value of a model's own scenario table out of its range, as `table.field = value:
/// expected` (the executor puts the file's name in front).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{table}.{field} = {value}: {expected}")]
pub struct ValueError {
    pub table: &'static str,
    pub field: &'static str,
    /// The value in its `Debug` form (`-0.5`, `NaN`, `[[1.0, 20.0]]`).
    pub value: String,
    /// What would be valid.
    pub expected: &'static str,
}

/// The checks of a table's values, in turn: the first that fails is the error
/// ([`ValueError`], naming the field, the value and what would be valid).
///
/// ```
/// use agents::derive::Checks;
/// struct Table {
///     agents: usize,
///     gain: f64,
///     delay_ms: f64,
///     initial: Vec<f64>,
/// }
/// let t = Table { agents: 3, gain: 0.5, delay_ms: f64::NAN, initial: vec![0.0, 1.0] };
/// let e = Checks::new("consensus")
///     .within("agents", t.agents, 3.., "3 or more")
///     .positive(&agents::fields!(t, gain))
///     .non_negative(&agents::fields!(t, delay_ms))
///     .that("initial", &t.initial, t.initial.len() == t.agents, "one value per agent")
///     .done()
///     .unwrap_err();
/// assert_eq!(e.to_string(), "consensus.delay_ms = NaN: a finite number >= 0");
/// ```
#[derive(Clone, Debug, PartialEq)]
#[must_use = "the checks say nothing until `done`"]
pub struct Checks {
    table: &'static str,
    failed: Option<ValueError>,
}

impl Checks {
    /// The checks of the table `[table]`, none failed yet.
    pub fn new(table: &'static str) -> Self {
        Checks {
            table,
            failed: None,
        }
    }

    /// `field = value` is valid if `ok`; `expected` says what is.
    pub fn that<V: fmt::Debug + ?Sized>(
        mut self,
        field: &'static str,
        value: &V,
        ok: bool,
        expected: &'static str,
    ) -> Self {
        if !ok && self.failed.is_none() {
            let (table, value) = (self.table, format!("{value:?}"));
            self.failed = Some(ValueError {
                table,
                field,
                value,
                expected,
            });
        }
        self
    }

    /// `field = value` within `range`; `expected` says what is valid.
    pub fn within<V: PartialOrd + fmt::Debug>(
        self,
        field: &'static str,
        value: V,
        range: impl RangeBounds<V>,
        expected: &'static str,
    ) -> Self {
        let ok = range.contains(&value);
        self.that(field, &value, ok, expected)
    }

    /// Each `(field, value)` a finite number > 0 (e.g. from [`crate::fields!`]).
    pub fn positive(self, fields: &[(&'static str, f64)]) -> Self {
        fields.iter().fold(self, |c, &(field, v)| {
            c.that(field, &v, v.is_finite() && v > 0.0, "a finite number > 0")
        })
    }

    /// Each `(field, value)` a finite number >= 0.
    pub fn non_negative(self, fields: &[(&'static str, f64)]) -> Self {
        fields.iter().fold(self, |c, &(field, v)| {
            c.that(field, &v, v.is_finite() && v >= 0.0, "a finite number >= 0")
        })
    }

    /// The first check that failed, if any.
    pub fn done(self) -> Result<(), ValueError> {
        self.failed.map_or(Ok(()), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::Checks;
    use crate::agent::{Body, BodyError, Record, Value};

    crate::record! {
        struct Rec {
            x: f64,
            n: u32,
            stop: bool,
        }
    }

    crate::body! {
        layout = "test.v1";
        struct Msg {
            a: f64,
            k: u64,
            v: [f64; 2],
        }
    }

    #[test]
    fn a_records_columns_and_values_follow_its_fields() {
        assert_eq!(Rec::COLUMNS, ["x", "n", "stop"]);
        let mut got = Vec::new();
        Rec {
            x: 0.5,
            n: 3,
            stop: true,
        }
        .values(&mut |v| got.push(v));
        assert_eq!(got, [Value::Float(0.5), Value::Int(3), Value::Bool(true)]);
    }

    #[test]
    fn a_body_names_the_field_that_is_not_finite() {
        assert_eq!(Msg::LAYOUT, "test.v1");
        let mut m = Msg::zeroed();
        assert_eq!(m.check(), Ok(()));
        m.v[1] = f64::INFINITY;
        assert_eq!(m.check(), Err(BodyError::NotFinite { field: "v" }));
        assert_eq!(m.valid_bytes(), 32);
    }

    #[test]
    fn the_first_value_out_of_range_is_named_with_what_is_valid() {
        let all_good = Checks::new("t")
            .that("n", &2, true, "2 or more")
            .within("m", 3, 1..=3, "1 to 3")
            .positive(&[("a", 1.0)])
            .non_negative(&[("b", 0.0)]);
        assert_eq!(all_good.clone().done(), Ok(()));
        let e = all_good
            .positive(&[("c", 0.5), ("d", 0.0)])
            .non_negative(&[("e", -1.0)])
            .that("f", &[1.0, f64::NAN][..], false, "finite")
            .done()
            .unwrap_err();
        assert_eq!(e.to_string(), "t.d = 0.0: a finite number > 0");
        let e = Checks::new("t")
            .non_negative(&[("b", f64::NAN)])
            .done()
            .unwrap_err();
        assert_eq!((e.field, e.value.as_str()), ("b", "NaN"));
        let e = Checks::new("t")
            .that("f", &[1.0, 2.0][..], false, "increasing")
            .done();
        assert_eq!(e.unwrap_err().to_string(), "t.f = [1.0, 2.0]: increasing");
        let e = Checks::new("t")
            .within("n", 1_usize, 2..=64, "2..=64")
            .done()
            .unwrap_err();
        assert_eq!(e.to_string(), "t.n = 1: 2..=64");
    }

    #[test]
    fn fields_are_named_as_they_are_read() {
        struct T {
            a: f64,
            b: f64,
        }
        let t = T { a: 1.0, b: -2.0 };
        assert_eq!(crate::fields!(t, b, a), [("b", -2.0), ("a", 1.0)]);
        let e = Checks::new("t")
            .positive(&crate::fields!(t, a, b))
            .done()
            .unwrap_err();
        assert_eq!(e.to_string(), "t.b = -2.0: a finite number > 0");
    }
}
