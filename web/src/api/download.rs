//! Downloads of the server's streamed exports, with progress. A streamed export has no
//! `Content-Length`, so the row count comes first (`?count_only=true`); then the body is read
//! chunk by chunk from the fetch response's `ReadableStream`, counting the rows that have
//! arrived whole; at the end the chunks become one `Blob` behind an object URL, for an
//! `<a download>` link.

use super::{ApiError, refused};
use gloo_net::http::{Method, RequestBuilder};
use protocol::api::{ExportCount, TOTAL_ROWS_HEADER};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_futures::JsFuture;
use web_sys::{
    AbortSignal, Blob, BlobPropertyBag, ReadableStreamDefaultReader, ReadableStreamReadResult, Url,
};

/// How an export's body delimits its rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowFormat {
    /// RFC 4180 CSV with a header line; a quoted field may hold line breaks.
    Csv,
    /// The server's xAPI array: `[`, then one statement per line, then `]`.
    XapiLines,
}

impl RowFormat {
    /// The format of an export file, by its name.
    pub fn of(file: &str) -> RowFormat {
        if file.ends_with(".json") {
            RowFormat::XapiLines
        } else {
            RowFormat::Csv
        }
    }
}

/// Counts the complete (newline-terminated) rows of a body fed in chunks cut anywhere. Works
/// on bytes: in UTF-8 neither `"` nor a line feed occurs inside a multi-byte character.
#[derive(Debug, Clone)]
pub struct RowCounter {
    format: RowFormat,
    /// CSV: inside a quoted field, where a line feed is data (`""` toggles twice).
    in_quotes: bool,
    /// xAPI: the next byte starts a line.
    at_line_start: bool,
    /// xAPI: the current line is a statement (starts with `{`).
    line_is_statement: bool,
    /// Complete records: CSV lines including the header, or xAPI statements.
    records: u64,
}

impl RowCounter {
    pub fn new(format: RowFormat) -> Self {
        RowCounter {
            format,
            in_quotes: false,
            at_line_start: true,
            line_is_statement: false,
            records: 0,
        }
    }

    pub fn feed(&mut self, chunk: &[u8]) {
        for &b in chunk {
            match self.format {
                RowFormat::Csv => match b {
                    b'"' => self.in_quotes = !self.in_quotes,
                    b'\n' if !self.in_quotes => self.records += 1,
                    _ => {}
                },
                RowFormat::XapiLines => {
                    if self.at_line_start {
                        self.line_is_statement = b == b'{';
                    }
                    self.at_line_start = b == b'\n';
                    if b == b'\n' && self.line_is_statement {
                        self.records += 1;
                        self.line_is_statement = false;
                    }
                }
            }
        }
    }

    /// Data rows so far (the CSV header is not one).
    pub fn rows(&self) -> u64 {
        match self.format {
            RowFormat::Csv => self.records.saturating_sub(1),
            RowFormat::XapiLines => self.records,
        }
    }
}

/// Where a download is: rows that have arrived whole, of the total the server announced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub rows: u64,
    pub total: u64,
    pub bytes: u64,
}

/// A finished download: the file, in the browser's memory, behind an object URL. The URL
/// holds the file until [`revoke`] is called with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Download {
    pub url: String,
    pub filename: String,
    pub progress: Progress,
}

/// Frees the file behind an object URL made by [`download`].
pub fn revoke(url: &str) {
    let _ = Url::revoke_object_url(url);
}

/// The file name of a `Content-Disposition: attachment; filename="…"` header.
pub fn attachment_name(disposition: &str) -> Option<String> {
    let rest = &disposition[disposition.find("filename=")? + "filename=".len()..];
    let name = match rest.strip_prefix('"') {
        Some(quoted) => &quoted[..quoted.find('"')?],
        None => rest.split(';').next()?.trim(),
    };
    // A name is all we take from it: no directories.
    let name = name.rsplit(['/', '\\']).next()?;
    (!name.is_empty()).then(|| name.to_owned())
}

/// `path` with `count_only=true` added to its query.
fn count_path(path: &str) -> String {
    let sep = if path.contains('?') { '&' } else { '?' };
    format!("{path}{sep}count_only=true")
}

/// The transfer broke off (the server ends a failing export's body with an error, so that a
/// short file is never taken for a whole one).
fn interrupted(status: u16, rows: u64, cause: &JsValue) -> ApiError {
    let cause = js_text(cause);
    ApiError {
        status,
        code: "interrupted".into(),
        message: format!(
            "The export stopped after {rows} rows, before it was complete ({cause}); download it again."
        ),
        field: None,
    }
}

fn browser_refused(what: &str, cause: &JsValue) -> ApiError {
    ApiError::local(
        "client",
        format!("The browser could not {what} ({}).", js_text(cause)),
        None,
    )
}

/// A JavaScript error's message.
fn js_text(v: &JsValue) -> String {
    v.dyn_ref::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .or_else(|| v.as_string())
        .unwrap_or_else(|| "no reason given".into())
}

/// Downloads the export at `path`: its row count first, then its body as a stream, calling
/// `on_progress` after each chunk. `fallback_name` names the file when the server does not.
pub async fn download(
    path: &str,
    fallback_name: &str,
    format: RowFormat,
    abort: Option<&AbortSignal>,
    mut on_progress: impl FnMut(Progress),
) -> Result<Download, ApiError> {
    let announced: ExportCount = super::get(count_path(path)).await?;
    on_progress(Progress {
        rows: 0,
        total: announced.rows,
        bytes: 0,
    });

    let resp = RequestBuilder::new(path)
        .method(Method::GET)
        .abort_signal(abort)
        .send()
        .await
        .map_err(ApiError::network)?;
    let status = resp.status();
    if !resp.ok() {
        let text = resp.text().await.unwrap_or_default();
        return Err(refused(status, path, &text));
    }
    let headers = resp.headers();
    // The body's own count (the same query, just before it streamed) wins over the first.
    let total = headers
        .get(TOTAL_ROWS_HEADER)
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(announced.rows);
    let content_type = headers
        .get("content-type")
        .unwrap_or_else(|| "application/octet-stream".into());
    let filename = headers
        .get("content-disposition")
        .and_then(|d| attachment_name(&d))
        .unwrap_or_else(|| fallback_name.to_owned());
    let body = resp
        .body()
        .ok_or_else(|| ApiError::bad_response(status, "the answer has no body to read from"))?;
    let reader: ReadableStreamDefaultReader = body.get_reader().unchecked_into();

    let chunks = js_sys::Array::new();
    let mut counter = RowCounter::new(format);
    let mut buf = Vec::new();
    let mut progress = Progress {
        rows: 0,
        total,
        bytes: 0,
    };
    on_progress(progress);
    loop {
        let read = JsFuture::from(reader.read())
            .await
            .map_err(|e| interrupted(status, counter.rows(), &e))?;
        let read: ReadableStreamReadResult = read.unchecked_into();
        if read.get_done().unwrap_or(false) {
            break;
        }
        let chunk: js_sys::Uint8Array = read.get_value().unchecked_into();
        buf.resize(chunk.length() as usize, 0);
        chunk.copy_to(&mut buf);
        counter.feed(&buf);
        chunks.push(&chunk);
        progress.rows = counter.rows();
        progress.bytes += buf.len() as u64;
        on_progress(progress);
    }

    let options = BlobPropertyBag::new();
    options.set_type(&content_type);
    let blob = Blob::new_with_u8_array_sequence_and_options(&chunks, &options)
        .map_err(|e| browser_refused("hold the file", &e))?;
    let url = Url::create_object_url_with_blob(&blob)
        .map_err(|e| browser_refused("offer the file", &e))?;
    Ok(Download {
        url,
        filename,
        progress,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `body` cut into pieces of every size from 1 to its length; each way must count
    /// `rows`.
    fn check(format: RowFormat, body: &str, rows: u64) {
        let bytes = body.as_bytes();
        for size in 1..=bytes.len().max(1) {
            let mut c = RowCounter::new(format);
            for piece in bytes.chunks(size) {
                c.feed(piece);
            }
            assert_eq!(c.rows(), rows, "{body:?} in pieces of {size}");
        }
    }

    #[test]
    fn csv_rows_are_lines_after_the_header() {
        check(RowFormat::Csv, "", 0);
        check(RowFormat::Csv, "a,b\n", 0);
        check(RowFormat::Csv, "a,b\n1,2\n3,4\n", 2);
        check(RowFormat::Csv, "a,b\r\n1,2\r\n", 1);
        // A row is counted once its line feed has arrived.
        check(RowFormat::Csv, "a,b\n1,2\n3,", 1);
    }

    #[test]
    fn csv_line_breaks_inside_quotes_are_data() {
        check(
            RowFormat::Csv,
            "a,b\n\"x\ny\",2\n\"say \"\"hi\"\"\n\",3\n",
            2,
        );
        check(RowFormat::Csv, "a\n\"é\nü\"\n", 1);
    }

    #[test]
    fn xapi_rows_are_statement_lines() {
        check(RowFormat::XapiLines, "[\n]\n", 0);
        check(RowFormat::XapiLines, "[\n{\"id\":\"1\"}\n]\n", 1);
        check(
            RowFormat::XapiLines,
            "[\n{\"id\":\"1\"},\n{\"id\":\"2\"},\n{\"verb\":{\"x\":1}}\n]\n",
            3,
        );
        check(RowFormat::XapiLines, "[\n{\"id\":\"1\"},\n{\"id\"", 1);
    }

    #[test]
    fn formats_follow_the_file_name() {
        assert_eq!(RowFormat::of("trials.csv"), RowFormat::Csv);
        assert_eq!(RowFormat::of("xapi.json"), RowFormat::XapiLines);
    }

    #[test]
    fn attachment_names_are_read_without_directories() {
        let name = |d: &str| attachment_name(d);
        assert_eq!(
            name("attachment; filename=\"study-3-trials.csv\"").as_deref(),
            Some("study-3-trials.csv")
        );
        assert_eq!(
            name("attachment; filename=plain.csv; size=3").as_deref(),
            Some("plain.csv")
        );
        assert_eq!(
            name("attachment; filename=\"../../x.csv\"").as_deref(),
            Some("x.csv")
        );
        assert_eq!(name("attachment"), None);
        assert_eq!(name("attachment; filename=\"\""), None);
    }

    #[test]
    fn the_count_is_asked_in_the_query() {
        assert_eq!(
            count_path("/api/v1/exports/studies/1/trials.csv"),
            "/api/v1/exports/studies/1/trials.csv?count_only=true"
        );
        assert_eq!(
            count_path("/api/v1/exports/xapi.json?study=1"),
            "/api/v1/exports/xapi.json?study=1&count_only=true"
        );
    }
}
