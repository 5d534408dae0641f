//! Streaming in constant memory: a task fetches rows with `sqlx::query(..).fetch(..)` (a row
//! stream, never the whole result), formats them into chunks of about [`CHUNK_BYTES`] and
//! sends them through a bounded channel of [`CHANNEL_CHUNKS`] to a spool: an unnamed
//! temporary file that takes the chunks as fast as the query makes them, and that the response
//! body reads from at the client's pace. So the query (and the pool connection it holds) runs
//! at the database's speed, never the client's: a slow or stalled download holds a file, not
//! one of the pool's few connections. A client that goes away ends the spool, and the query
//! with it.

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

/// Runs `produce` in its own task and returns the body it streams, through a spool file.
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
    match tempfile::tempfile().and_then(|f| Ok((f.try_clone()?, f))) {
        Ok((writer, reader)) => spool(rx, writer, reader),
        Err(e) => {
            // No spool: stream straight from the query, at the client's pace.
            tracing::warn!(error = %e, "no temporary file for an export spool");
            Body::from_stream(futures::stream::unfold(rx, |mut rx| async move {
                rx.recv().await.map(|c| (c, rx))
            }))
        }
    }
}

/// How far the spool has been written: bytes, and how it ended (`None` while writing).
#[derive(Clone, Debug)]
struct Spooled {
    bytes: u64,
    end: Option<Result<(), String>>,
}

/// Copies the producer's chunks into `writer` as they come, and returns a body that reads
/// them back from `reader` as the client takes them.
fn spool(mut rx: mpsc::Receiver<Chunk>, writer: std::fs::File, reader: std::fs::File) -> Body {
    use std::os::unix::fs::FileExt as _;
    let (progress, watch) = tokio::sync::watch::channel(Spooled {
        bytes: 0,
        end: None,
    });
    let writer = std::sync::Arc::new(writer);
    tokio::spawn(async move {
        let mut at = 0_u64;
        let end = loop {
            // The client is gone: stop reading, which stops the query.
            let chunk = tokio::select! {
                c = rx.recv() => c,
                () = progress.closed() => return,
            };
            match chunk {
                None => break Ok(()),
                Some(Err(e)) => break Err(e.to_string()),
                Some(Ok(text)) => {
                    let w = writer.clone();
                    let offset = at;
                    let len = text.len() as u64;
                    let written = tokio::task::spawn_blocking(move || {
                        w.write_all_at(text.as_bytes(), offset)
                    })
                    .await;
                    if !matches!(written, Ok(Ok(()))) {
                        tracing::error!("an export spool could not be written");
                        break Err("the export failed; the cause is logged".into());
                    }
                    at += len;
                    progress.send_replace(Spooled {
                        bytes: at,
                        end: None,
                    });
                }
            }
        };
        progress.send_replace(Spooled {
            bytes: at,
            end: Some(end),
        });
    });
    let reader = std::sync::Arc::new(reader);
    Body::from_stream(futures::stream::unfold(
        (watch, reader, 0_u64, false),
        |(mut watch, reader, at, done)| async move {
            if done {
                return None;
            }
            let state = watch
                .wait_for(|s| s.bytes > at || s.end.is_some())
                .await
                .map(|s| s.clone())
                .ok()?;
            if state.bytes > at {
                let len = (state.bytes - at).min(CHUNK_BYTES as u64) as usize;
                let r = reader.clone();
                let read = tokio::task::spawn_blocking(move || {
                    let mut buf = vec![0_u8; len];
                    r.read_exact_at(&mut buf, at).map(|()| buf)
                })
                .await
                .map_err(std::io::Error::other)
                .and_then(|r| r);
                return Some(match read {
                    Ok(buf) => (
                        Ok(axum::body::Bytes::from(buf)),
                        (watch, reader, at + len as u64, false),
                    ),
                    Err(e) => (Err(e), (watch, reader, at, true)),
                });
            }
            match state.end {
                Some(Err(e)) => Some((Err(std::io::Error::other(e)), (watch, reader, at, true))),
                _ => None,
            }
        },
    ))
}

/// Appends one CSV field (RFC 4180: quoted when it holds a comma, quote or line break).
///
/// A cell a spreadsheet would read as a formula (OWASP's rule: it begins with `=`, `+`, `-`,
/// `@`, a tab or a carriage return) is neutralised with a leading `'` and quoted, so a
/// researcher who opens the file runs nothing a trainee typed. A plain number (`-3.5`,
/// `+1e3`) is data and is left as it is.
pub fn csv_field(out: &mut String, v: Option<&str>) {
    let Some(v) = v else { return };
    let formula = v.starts_with(['=', '+', '-', '@', '\t', '\r']) && v.parse::<f64>().is_err();
    if formula || v.contains([',', '"', '\n', '\r']) {
        out.push('"');
        if formula {
            out.push('\'');
        }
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

    async fn body_text(body: Body) -> Result<String, String> {
        let bytes = axum::body::to_bytes(body, usize::MAX)
            .await
            .map_err(|e| e.to_string())?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    #[tokio::test]
    async fn a_spooled_body_is_every_chunk_in_order() {
        let body = spawn_body(|mut sink: Sink| async move {
            for i in 0..5000 {
                csv_record(
                    sink.buf(),
                    [Some(i.to_string().as_str()), Some("x".repeat(40).as_str())],
                );
                if !sink.maybe_flush().await {
                    return;
                }
            }
            sink.flush().await;
        });
        let text = body_text(body).await.unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5000);
        assert!(
            lines
                .iter()
                .enumerate()
                .all(|(i, l)| l.starts_with(&format!("{i},")))
        );
    }

    #[tokio::test]
    async fn the_producer_finishes_while_the_client_has_not_read() {
        // Far more than the channel holds: without the spool the producer would wait for the
        // client (and hold its pool connection) until the client read.
        let (done_tx, done_rx) = tokio::sync::oneshot::channel();
        let body = spawn_body(|mut sink: Sink| async move {
            for _ in 0..(CHANNEL_CHUNKS * 20) {
                sink.buf().push_str(&"y".repeat(CHUNK_BYTES));
                if !sink.maybe_flush().await {
                    return;
                }
            }
            sink.flush().await;
            let _ = done_tx.send(());
        });
        tokio::time::timeout(std::time::Duration::from_secs(20), done_rx)
            .await
            .expect("the producer finished without a reader")
            .unwrap();
        let text = body_text(body).await.unwrap();
        assert_eq!(text.len(), CHANNEL_CHUNKS * 20 * CHUNK_BYTES);
    }

    #[tokio::test]
    async fn a_failure_mid_stream_aborts_the_body() {
        let body = spawn_body(|mut sink: Sink| async move {
            sink.buf().push_str("a,b\r\n");
            sink.flush().await;
            sink.fail(anyhow::anyhow!("boom")).await;
        });
        assert!(body_text(body).await.is_err());
    }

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

    fn cell(v: &str) -> String {
        let mut s = String::new();
        csv_field(&mut s, Some(v));
        s
    }

    #[test]
    fn cells_a_spreadsheet_would_run_are_neutralised() {
        for (v, written) in [
            (
                "=HYPERLINK(\"http://x\")",
                "\"'=HYPERLINK(\"\"http://x\"\")\"",
            ),
            ("+cmd|' /C calc'!A0", "\"'+cmd|' /C calc'!A0\""),
            ("-2+3", "\"'-2+3\""),
            ("@SUM(A1)", "\"'@SUM(A1)\""),
            ("\t=1", "\"'\t=1\""),
            ("\r=1", "\"'\r=1\""),
        ] {
            assert_eq!(cell(v), written, "{v:?}");
        }
    }

    #[test]
    fn numbers_and_plain_text_are_left_as_they_are() {
        for v in ["-3.5", "+1e3", "-0", "12", "clonus", "a-b", "x=y"] {
            assert_eq!(cell(v), v);
        }
    }
}
