//! What a model need not write by hand: a record's columns and values ([`crate::record!`])
//! and a packet body of numbers ([`crate::body!`]).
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

#[cfg(test)]
mod tests {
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
}
