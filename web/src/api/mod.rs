//! The one place that talks HTTP to the server: JSON in, JSON out, the CSRF header on every
//! state-changing request, and the server's error body turned into an [`ApiError`].
//!
//! The session itself is an HttpOnly cookie the browser sends on its own (same origin); the
//! CSRF token comes from the login response and `GET /api/v1/auth/me` and is kept here.

pub(crate) use protocol::api::encode_component;

pub mod download;
pub mod upload;

use gloo_net::http::{Method, RequestBuilder};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::cell::RefCell;
use std::fmt;
use std::rc::Rc;

/// The header the server checks on POST, PUT, PATCH and DELETE.
pub const CSRF_HEADER: &str = "X-CSRF-Token";

/// A failed request, in words a person can act on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    /// The HTTP status; 0 when no response arrived at all.
    pub status: u16,
    /// The server's stable error code (`validation`, `unauthorized`, ...), or one of ours:
    /// `network` (no response) and `bad_response` (a body we could not read).
    pub code: String,
    pub message: String,
    /// The request field at fault, when the server named one.
    pub field: Option<String>,
}

impl ApiError {
    pub fn network(cause: impl fmt::Display) -> Self {
        ApiError {
            status: 0,
            code: "network".into(),
            message: format!("The server could not be reached ({cause})."),
            field: None,
        }
    }

    /// A refusal made here, before any request: in the server's words and format.
    pub fn local(code: &str, message: impl Into<String>, field: Option<&str>) -> Self {
        ApiError {
            status: 0,
            code: code.into(),
            message: message.into(),
            field: field.map(Into::into),
        }
    }

    fn bad_response(status: u16, cause: impl fmt::Display) -> Self {
        ApiError {
            status,
            code: "bad_response".into(),
            message: format!("The server's answer could not be read ({cause})."),
            field: None,
        }
    }

    /// Turns a non-2xx response body into an error; a body that is not the server's error
    /// format still yields a readable message.
    pub fn from_response(status: u16, body: &str) -> Self {
        match serde_json::from_str::<protocol::api::ErrorBody>(body) {
            Ok(b) => ApiError {
                status,
                code: b.error.code,
                message: b.error.message,
                field: b.error.field,
            },
            Err(_) => ApiError {
                status,
                code: format!("http_{status}"),
                message: default_message(status).into(),
                field: None,
            },
        }
    }

    pub fn is_unauthorized(&self) -> bool {
        self.status == 401
    }
}

fn default_message(status: u16) -> &'static str {
    match status {
        400 => "The request was not accepted.",
        401 => "You are not logged in.",
        403 => "You are not allowed to do this.",
        404 => "Not found.",
        409 => "This conflicts with the current state.",
        413 => "The request is too large.",
        422 => "Some input is not valid.",
        429 => "Too many requests; try again shortly.",
        500..=599 => "The server failed; try again.",
        _ => "The request failed.",
    }
}

impl fmt::Display for ApiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)?;
        if let Some(field) = &self.field {
            write!(f, " (field: {field})")?;
        }
        Ok(())
    }
}

impl std::error::Error for ApiError {}

thread_local! {
    static CSRF_TOKEN: RefCell<Option<String>> = const { RefCell::new(None) };
    static ON_UNAUTHORIZED: RefCell<Option<Rc<dyn Fn()>>> = const { RefCell::new(None) };
}

/// Remembers (or forgets) the session's CSRF token.
pub fn set_csrf_token(token: Option<String>) {
    CSRF_TOKEN.with(|t| *t.borrow_mut() = token);
}

fn csrf_token() -> Option<String> {
    CSRF_TOKEN.with(|t| t.borrow().clone())
}

/// Called whenever a request other than the login itself comes back 401, so that an expired
/// session sends the user back to the login screen wherever they are.
pub fn on_unauthorized(hook: impl Fn() + 'static) {
    ON_UNAUTHORIZED.with(|h| *h.borrow_mut() = Some(Rc::new(hook)));
}

fn unauthorized() {
    if let Some(hook) = ON_UNAUTHORIZED.with(|h| h.borrow().clone()) {
        hook();
    }
}

// Paths are taken as `impl AsRef<str>` so that a `String` built in a resource's fetcher
// moves into the request's future instead of being borrowed from the closure.

pub async fn get<T: DeserializeOwned>(path: impl AsRef<str>) -> Result<T, ApiError> {
    send(Method::GET, path.as_ref(), None::<&()>).await
}

pub async fn post<B: Serialize, T: DeserializeOwned>(
    path: impl AsRef<str>,
    body: &B,
) -> Result<T, ApiError> {
    send(Method::POST, path.as_ref(), Some(body)).await
}

/// A POST without a body (logout, end of a session, ...).
pub async fn post_empty<T: DeserializeOwned>(path: impl AsRef<str>) -> Result<T, ApiError> {
    send(Method::POST, path.as_ref(), None::<&()>).await
}

pub async fn patch<B: Serialize, T: DeserializeOwned>(
    path: impl AsRef<str>,
    body: &B,
) -> Result<T, ApiError> {
    send(Method::PATCH, path.as_ref(), Some(body)).await
}

pub async fn delete<T: DeserializeOwned>(path: impl AsRef<str>) -> Result<T, ApiError> {
    send(Method::DELETE, path.as_ref(), None::<&()>).await
}

async fn send<B: Serialize, T: DeserializeOwned>(
    method: Method,
    path: &str,
    body: Option<&B>,
) -> Result<T, ApiError> {
    let changes_state = method != Method::GET && method != Method::HEAD;
    let mut req = RequestBuilder::new(path)
        .method(method)
        .header("Accept", "application/json");
    if changes_state && let Some(token) = csrf_token() {
        req = req.header(CSRF_HEADER, &token);
    }
    let req = match body {
        Some(b) => req.json(b),
        None => req.build(),
    }
    .map_err(ApiError::network)?;
    let resp = req.send().await.map_err(ApiError::network)?;
    let status = resp.status();
    let text = resp
        .text()
        .await
        .map_err(|e| ApiError::bad_response(status, e))?;
    if !(200..300).contains(&status) {
        return Err(refused(status, path, &text));
    }
    decode(status, &text)
}

/// A non-2xx answer to a request for `path` as an error; a 401 (other than a failed login)
/// also sends the user back to the login screen.
fn refused(status: u16, path: &str, body: &str) -> ApiError {
    let err = ApiError::from_response(status, body);
    // A wrong current password (a 401 naming `current_password`) is an answer to the form,
    // not a session that ended.
    let about_a_field = err.field.as_deref() == Some("current_password");
    if err.is_unauthorized() && path != protocol::api::LOGIN_PATH && !about_a_field {
        unauthorized();
    }
    err
}

/// Reads a 2xx body; an empty one (204) reads as JSON `null`, so `()` and `Option<_>` work.
fn decode<T: DeserializeOwned>(status: u16, text: &str) -> Result<T, ApiError> {
    let text = if text.trim().is_empty() { "null" } else { text };
    serde_json::from_str(text).map_err(|e| ApiError::bad_response(status, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_error(status: u16, body: &str, code: &str, message: &str, field: Option<&str>) {
        let e = ApiError::from_response(status, body);
        assert_eq!(
            (e.code.as_str(), e.message.as_str(), e.field.as_deref()),
            (code, message, field)
        );
    }

    #[test]
    fn server_error_bodies_keep_message_and_field() {
        check_error(
            422,
            r#"{"error":{"code":"validation","message":"Enter an email.","field":"email"}}"#,
            "validation",
            "Enter an email.",
            Some("email"),
        );
        check_error(
            401,
            r#"{"error":{"code":"unauthorized","message":"Wrong email or password.","field":null}}"#,
            "unauthorized",
            "Wrong email or password.",
            None,
        );
    }

    #[test]
    fn other_bodies_still_read_in_words() {
        check_error(
            502,
            "<html>bad gateway</html>",
            "http_502",
            "The server failed; try again.",
            None,
        );
        check_error(404, "", "http_404", "Not found.", None);
    }

    #[test]
    fn empty_success_bodies_decode_as_unit() {
        decode::<()>(204, "").unwrap();
        assert_eq!(decode::<Option<u8>>(200, " ").unwrap(), None);
    }

    #[test]
    fn components_are_percent_encoded() {
        assert_eq!(encode_component("arm-1"), "arm-1");
        assert_eq!(encode_component("a b/é"), "a%20b%2F%C3%A9");
    }
}
