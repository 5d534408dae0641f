//! Extractors that reject in the API's error shape and name the field at fault:
//! [`ApiJson`] (bodies; unknown fields, wrong types and bad values name their JSON path),
//! [`ApiQuery`] (query strings) and [`ApiPath`] (path parameters).

use super::error::ApiError;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// A JSON body. Deserialisation goes through `serde_path_to_error`, so the error names the
/// path (`answers[2].score`), and through the domain types' `parse`, so bad values are
/// refused with the type's own message.
pub struct ApiJson<T>(pub T);

impl<T, S> FromRequest<S> for ApiJson<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let is_json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.split(';').next())
            .is_some_and(|mime| {
                let mime = mime.trim();
                mime.eq_ignore_ascii_case("application/json")
                    || (mime.starts_with("application/") && mime.ends_with("+json"))
            });
        if !is_json {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the body as JSON with `Content-Type: application/json`",
            ));
        }
        let bytes = Bytes::from_request(req, state)
            .await
            .map_err(body_rejection)?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// Parses JSON bytes into `T`, naming the field of the first error.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    match serde_path_to_error::deserialize::<_, T>(de) {
        Ok(v) => Ok(v),
        Err(e) => {
            let path = e.path().to_string();
            let inner = e.into_inner();
            Err(json_error(&path, &inner))
        }
    }
}

fn json_error(path: &str, e: &serde_json::Error) -> ApiError {
    use serde_json::error::Category;
    let msg = e.to_string();
    // serde_json appends " at line L column C"; people need the field, not the column.
    let clean = msg.split(" at line ").next().unwrap_or(&msg).to_owned();
    match e.classify() {
        Category::Syntax | Category::Eof => ApiError::bad_request(
            "malformed_json",
            format!("the body is not valid JSON: {clean}"),
        ),
        Category::Io => ApiError::bad_request("malformed_json", clean),
        Category::Data => {
            let field = data_error_field(path, &clean);
            ApiError::invalid(field, clean)
        }
    }
}

/// The field a data error is about: serde's path, extended by the field named in an
/// "unknown field `x`" or "missing field `x`" message (the path stops at the parent).
fn data_error_field(path: &str, msg: &str) -> String {
    let named = ["unknown field `", "missing field `"]
        .iter()
        .find_map(|p| msg.strip_prefix(p))
        .and_then(|rest| rest.split('`').next());
    let parent = if path == "." { "" } else { path };
    // serde_path_to_error already ends the path with an unknown field's name.
    let named = named.filter(|n| parent != *n && !parent.ends_with(&format!(".{n}")));
    match named {
        Some(name) if parent.is_empty() => name.to_owned(),
        Some(name) => format!("{parent}.{name}"),
        None if parent.is_empty() => "body".to_owned(),
        None => parent.to_owned(),
    }
}

fn body_rejection(r: BytesRejection) -> ApiError {
    if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            "the request body is too large",
        )
        .with_field("body")
    } else {
        ApiError::bad_request("unreadable_body", r.body_text())
    }
}

impl<T: Serialize> IntoResponse for ApiJson<T> {
    fn into_response(self) -> Response {
        axum::Json(self.0).into_response()
    }
}

/// Query-string parameters, deserialised like [`ApiJson`] and naming the parameter at fault.
pub struct ApiQuery<T>(pub T);

impl<T, S> FromRequestParts<S> for ApiQuery<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let raw = parts.uri.query().unwrap_or("");
        let de = serde_urlencoded::Deserializer::new(form_urlencoded_parse(raw));
        serde_path_to_error::deserialize::<_, T>(de)
            .map(ApiQuery)
            .map_err(|e| {
                let path = e.path().to_string();
                let msg = e.into_inner().to_string();
                ApiError::invalid(data_error_field(&path, &msg), msg)
            })
    }
}

fn form_urlencoded_parse(raw: &str) -> form_urlencoded::Parse<'_> {
    form_urlencoded::parse(raw.as_bytes())
}

/// Path parameters; a value of the wrong type is a 404 for that resource would hide typos,
/// so it is a 422 naming the parameter instead.
pub struct ApiPath<T>(pub T);

impl<T, S> FromRequestParts<S> for ApiPath<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        match Path::<T>::from_request_parts(parts, state).await {
            Ok(Path(v)) => Ok(ApiPath(v)),
            Err(r) => Err(ApiError::invalid("path", r.body_text())),
        }
    }
}

/// A raw `application/zip` body (a dataset upload), read whole under the route's body limit.
pub struct ZipBody(pub Bytes);

impl<S> FromRequest<S> for ZipBody
where
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let is_zip = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.split(';').next())
            .is_some_and(|mime| mime.trim().eq_ignore_ascii_case("application/zip"));
        if !is_zip {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the dataset as the raw body with `Content-Type: application/zip`",
            )
            .with_field("Content-Type"));
        }
        Bytes::from_request(req, state)
            .await
            .map(ZipBody)
            .map_err(body_rejection)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        score: crate::domain::LikertScore,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        name: String,
        answers: Vec<Inner>,
    }

    fn check(body: &str, status: u16, field: Option<&str>) {
        match parse_json::<Outer>(body.as_bytes()) {
            Ok(v) => assert_eq!(status, 200, "{body} parsed as {v:?}"),
            Err(e) => {
                assert_eq!(e.status.as_u16(), status, "{body}: {e:?}");
                assert_eq!(e.field.as_deref(), field, "{body}: {e:?}");
            }
        }
    }

    #[test]
    fn rejections_name_the_field() {
        check(r#"{"name":"a","answers":[{"score":3}]}"#, 200, None);
        check(
            r#"{"name":"a","answers":[{"score":6}]}"#,
            422,
            Some("answers[0].score"),
        );
        check(
            r#"{"name":"a","answers":[{"score":3},{"score":0}]}"#,
            422,
            Some("answers[1].score"),
        );
        check(
            r#"{"name":"a","answers":[{"score":"3"}]}"#,
            422,
            Some("answers[0].score"),
        );
        check(r#"{"name":1,"answers":[]}"#, 422, Some("name"));
        check(r#"{"answers":[]}"#, 422, Some("name"));
        check(r#"{"name":"a","answers":[],"extra":1}"#, 422, Some("extra"));
        check(
            r#"{"name":"a","answers":[{"score":3,"x":1}]}"#,
            422,
            Some("answers[0].x"),
        );
        check(r#"{"name":"a""#, 400, None);
        check(r#"[]"#, 422, Some("body"));
    }
}
