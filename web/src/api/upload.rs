//! A file sent as a request's raw body with upload progress, which `fetch` cannot report:
//! through `XMLHttpRequest`, with the same CSRF header and error format as the rest of `api`.

use super::{ApiError, CSRF_HEADER, csrf_token, decode, refused};
use serde::de::DeserializeOwned;
use wasm_bindgen::JsCast;
use wasm_bindgen::closure::Closure;
use web_sys::{Blob, ProgressEvent, XmlHttpRequest};

/// Bytes sent of the body's total.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sent {
    pub bytes: u64,
    pub total: u64,
}

fn js_error(e: wasm_bindgen::JsValue) -> ApiError {
    ApiError::network(
        e.as_string()
            .unwrap_or_else(|| "the browser refused the request".into()),
    )
}

/// POSTs `body` to `path` as `content_type`, calling `on_progress` as it is sent; the JSON
/// answer, or the server's error.
pub async fn post_file<T: DeserializeOwned>(
    path: &str,
    content_type: &str,
    body: &Blob,
    on_progress: impl Fn(Sent) + 'static,
) -> Result<T, ApiError> {
    let xhr = XmlHttpRequest::new().map_err(js_error)?;
    xhr.open("POST", path).map_err(js_error)?;
    xhr.set_request_header("Content-Type", content_type)
        .map_err(js_error)?;
    xhr.set_request_header("Accept", "application/json")
        .map_err(js_error)?;
    if let Some(token) = csrf_token() {
        xhr.set_request_header(CSRF_HEADER, &token)
            .map_err(js_error)?;
    }
    let progress = Closure::<dyn FnMut(ProgressEvent)>::new(move |e: ProgressEvent| {
        if e.length_computable() {
            on_progress(Sent {
                bytes: e.loaded() as u64,
                total: e.total() as u64,
            });
        }
    });
    if let Ok(upload) = xhr.upload() {
        upload.set_onprogress(Some(progress.as_ref().unchecked_ref()));
    }
    // `loadend` follows success, error and abort alike; the status tells them apart.
    let ended = js_sys::Promise::new(&mut |resolve, _reject| {
        xhr.set_onloadend(Some(&resolve));
    });
    xhr.send_with_opt_blob(Some(body)).map_err(js_error)?;
    let _ = wasm_bindgen_futures::JsFuture::from(ended).await;
    drop(progress);
    let status = xhr.status().unwrap_or(0);
    if status == 0 {
        return Err(ApiError::network("the upload did not complete"));
    }
    let text = xhr.response_text().ok().flatten().unwrap_or_default();
    if !(200..300).contains(&status) {
        return Err(refused(status, path, &text));
    }
    decode(status, &text)
}
