//! Streaming in constant memory: a task fetches rows with `sqlx::query(..).fetch(..)` (a row
//! stream, never the whole result), formats them into chunks of about [`CHUNK_BYTES`] and
//! sends them through a bounded channel of [`CHANNEL_CHUNKS`]; the response body is the
//! receiving end (`Body::from_stream`). A slow client slows the query down instead of
//! filling memory; a client that goes away drops the receiver and the task stops.

use axum::body::Body;
use tokio::sync::mpsc;

/// A chunk is flushed to the client once it holds this many bytes.
pub const CHUNK_BYTES: usize = 64 * 1024;
/// Chunks in flight between the query and the client.
pub const CHANNEL_CHUNKS: usize = 4;

pub type Chunk = Result<String, std::io::Error>;

/// Where the producing task writes; `push` returns false once the client is gone.
pub struct Sink {
    tx: mpsc::Sender<Chunk>,
    buf: String,
}

impl Sink {
    pub fn buf(&mut self) -> &mut String {
        &mut self.buf
    }

    /// Sends the buffer when it is full. False: the client went away, stop producing.
    pub async fn maybe_flush(&mut self) -> bool {
        if self.buf.len() >= CHUNK_BYTES {
            self.flush().await
        } else {
            true
        }
    }

    pub async fn flush(&mut self) -> bool {
        if self.buf.is_empty() {
            return true;
        }
        let chunk = std::mem::replace(&mut self.buf, String::with_capacity(CHUNK_BYTES + 1024));
        self.tx.send(Ok(chunk)).await.is_ok()
    }

    /// Ends the body with an error (the client sees an aborted transfer, never a silently
    /// short file).
    pub async fn fail(self, e: anyhow::Error) {
        tracing::error!(error = ?e, "an export failed mid-stream");
        let _ = self
            .tx
            .send(Err(std::io::Error::other(
                "the export failed; the cause is logged",
            )))
            .await;
    }
}

/// Runs `produce` in its own task and returns the body it streams.
pub fn spawn_body<F, Fut>(produce: F) -> Body
where
    F: FnOnce(Sink) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = mpsc::channel::<Chunk>(CHANNEL_CHUNKS);
    tokio::spawn(produce(Sink {
        tx,
        buf: String::with_capacity(CHUNK_BYTES + 1024),
    }));
    Body::from_stream(futures::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|c| (c, rx))
    }))
}

/// Appends one CSV field (RFC 4180: quoted when it holds a comma, quote or line break).
pub fn csv_field(out: &mut String, v: Option<&str>) {
    let Some(v) = v else { return };
    if v.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&v.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(v);
    }
}

/// Appends one CSV record and its line end.
pub fn csv_record<'a>(out: &mut String, fields: impl IntoIterator<Item = Option<&'a str>>) {
    for (i, f) in fields.into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        csv_field(out, f);
    }
    out.push_str("\r\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_what_needs_it() {
        let mut s = String::new();
        csv_record(
            &mut s,
            [
                Some("a"),
                None,
                Some("b,c"),
                Some("say \"hi\""),
                Some("x\ny"),
            ],
        );
        assert_eq!(s, "a,,\"b,c\",\"say \"\"hi\"\"\",\"x\ny\"\r\n");
    }
}
