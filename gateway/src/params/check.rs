//! Validation: [`Check`] turns a value out of its range into a [`ParamError`] naming the file
//! and the key, and `checked_params!` declares a parameter struct whose every field carries
//! its rule, so that a field and its range are written once, side by side.

use super::ParamError;

/// Declares a `Copy` parameter struct (attributes as given) in which each field is followed
/// by its rule, and an inherent `check_ranges(&self, &Check, section)` that applies the rules
/// in declaration order, naming keys `section.field`:
///
/// - `range(lo, hi)`: finite and within `[lo, hi]`;
/// - `count(lo, hi)`: an integer within `[lo, hi]`;
/// - `each(lo, hi)`: every element of an array within `[lo, hi]` (key `field[i]`);
/// - `every(lo, hi)`: the same, the key without the index;
/// - `optional(lo, hi)`: within `[lo, hi]` when present;
/// - `sign()`: exactly 1 or −1;
/// - `unchecked()`: any value.
///
/// A bound may name an earlier field of the same struct (`range(rom_min_deg, 180.0)`).
macro_rules! checked_params {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[$fmeta:meta])*
                pub $field:ident : $ty:ty = $rule:ident ( $($arg:expr),* $(,)? )
            ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl $name {
            /// Applies each field's rule, in declaration order; keys are `section.field`.
            pub(crate) fn check_ranges(&self, c: &Check<'_>, section: &str) -> Result<(), ParamError> {
                #[allow(unused_variables)]
                let $name { $($field),* } = *self;
                $( checked_params!(@rule c, section, $field, $rule($($arg),*)); )*
                Ok(())
            }
        }
    };
    (@rule $c:ident, $section:ident, $field:ident, range($lo:expr, $hi:expr)) => {
        $c.range(&format!("{}.{}", $section, stringify!($field)), $field, $lo, $hi)?
    };
    (@rule $c:ident, $section:ident, $field:ident, count($lo:expr, $hi:expr)) => {
        $c.count(&format!("{}.{}", $section, stringify!($field)), $field, $lo, $hi)?
    };
    (@rule $c:ident, $section:ident, $field:ident, each($lo:expr, $hi:expr)) => {
        $c.each(&format!("{}.{}", $section, stringify!($field)), &$field, $lo, $hi)?
    };
    (@rule $c:ident, $section:ident, $field:ident, every($lo:expr, $hi:expr)) => {
        for x in $field {
            $c.range(&format!("{}.{}", $section, stringify!($field)), x, $lo, $hi)?;
        }
    };
    (@rule $c:ident, $section:ident, $field:ident, optional($lo:expr, $hi:expr)) => {
        if let Some(x) = $field {
            $c.range(&format!("{}.{}", $section, stringify!($field)), x, $lo, $hi)?;
        }
    };
    (@rule $c:ident, $section:ident, $field:ident, sign()) => {
        if $field != 1.0 && $field != -1.0 {
            return Err($c.invalid(
                &format!("{}.{}", $section, stringify!($field)),
                format!("must be 1 or -1, got {}", $field),
            ));
        }
    };
    (@rule $c:ident, $section:ident, $field:ident, unchecked()) => {};
}

/// Checks values of one file; `file` names it in errors.
pub(crate) struct Check<'a> {
    pub(crate) file: &'a str,
}

impl Check<'_> {
    pub(crate) fn invalid(&self, key: &str, reason: String) -> ParamError {
        ParamError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            reason,
        }
    }

    pub(crate) fn range(&self, key: &str, x: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
        if x.is_finite() && (lo..=hi).contains(&x) {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be within [{lo}, {hi}], got {x}")))
        }
    }

    pub(crate) fn each<const N: usize>(
        &self,
        key: &str,
        xs: &[f64; N],
        lo: f64,
        hi: f64,
    ) -> Result<(), ParamError> {
        for (i, x) in xs.iter().enumerate() {
            self.range(&format!("{key}[{i}]"), *x, lo, hi)?;
        }
        Ok(())
    }

    pub(crate) fn count(&self, key: &str, x: u32, lo: u32, hi: u32) -> Result<(), ParamError> {
        self.range(key, f64::from(x), f64::from(lo), f64::from(hi))
    }
}
