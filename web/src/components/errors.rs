//! The one way errors are shown: [`ErrorMessage`], reached through an `ErrorBoundary` whose
//! fallback is [`errors_fallback`]. Pages render their `Result<_, ApiError>` values inside
//! such a boundary and never format errors themselves.

use crate::api::ApiError;
use leptos::prelude::*;

/// One error in words, with the field at fault when there is one.
#[component]
pub fn ErrorMessage(error: ApiError) -> impl IntoView {
    let field = error.field.clone();
    view! {
        <div class="error" role="alert" data-code=error.code.clone() data-status=error.status>
            <p class="error-message">{error.message.clone()}</p>
            {field.map(|f| view! { <p class="error-field">"Field: " <code>{f}</code></p> })}
        </div>
    }
}

/// The fallback of every `ErrorBoundary` in the app: each caught error through
/// [`ErrorMessage`]. Errors that are not [`ApiError`]s (a bug on our side) still show their
/// text.
pub fn errors_fallback(errors: ArcRwSignal<Errors>) -> impl IntoView {
    move || {
        errors
            .get()
            .into_iter()
            .map(|(_, e)| {
                let error = e
                    .downcast_ref::<ApiError>()
                    .cloned()
                    .unwrap_or_else(|| ApiError {
                        status: 0,
                        code: "client".into(),
                        message: e.to_string(),
                        field: None,
                    });
                view! { <ErrorMessage error/> }
            })
            .collect_view()
    }
}

/// Whether `error` is about `field`, for an input's `aria-invalid`.
pub fn names_field(error: &Option<ApiError>, field: &str) -> bool {
    error.as_ref().and_then(|e| e.field.as_deref()) == Some(field)
}

/// A form's error shown beside the input it names (`{field}-error`, for the input's
/// `aria-describedby`): the server's own words, e.g. its password policy.
#[component]
pub fn FieldError(error: RwSignal<Option<ApiError>>, field: &'static str) -> impl IntoView {
    move || {
        error
            .get()
            .filter(|e| e.field.as_deref() == Some(field))
            .map(|e| {
                view! {
                    <p class="field-error" id=format!("{field}-error") role="alert" data-code=e.code.clone()>
                        {e.message.clone()}
                    </p>
                }
            })
    }
}

/// A form's error that names none of its inputs, through [`ErrorMessage`].
#[component]
pub fn FormError(
    error: RwSignal<Option<ApiError>>,
    fields: &'static [&'static str],
) -> impl IntoView {
    move || {
        error
            .get()
            .filter(|e| !e.field.as_deref().is_some_and(|f| fields.contains(&f)))
            .map(|error| view! { <ErrorMessage error/> })
    }
}
