//! Pieces shared by several pages: the error view, the navigation header, the login guard.

pub mod chart;
pub mod confusion;
pub mod errors;
pub mod guard;
pub mod heatmap;
pub mod likert;
pub mod line_chart;
pub mod nav;

pub use errors::{ErrorMessage, FieldError, FormError, errors_fallback, names_field};
pub use guard::{RequireAuth, RequireRole};
pub use nav::Header;
