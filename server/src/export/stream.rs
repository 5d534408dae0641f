//! Streaming in constant memory: a task fetches rows with `sqlx::query(..).fetch(..)` (a row
//! stream, never the whole result), formats them into chunks of about [`CHUNK_BYTES`] and
//! sends them through a bounded channel of [`CHANNEL_CHUNKS`] to a spool: an unnamed
//! temporary file that takes the chunks as fast as the query makes them, and that the response
//! body reads from at the client's pace. So the query (and the pool connection it holds) runs
//! at the database's speed, never the client's: a slow or stalled download holds a file, not
//! one of the pool's few connections. A client that goes away ends the spool, and the query
//! with it.

use axum::body::Body;
pub use export_format::csv::csv_record;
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

/// The producer, and how long it may go without sending a chunk before it is stopped.
struct Producer {
    rx: mpsc::Receiver<Chunk>,
    task: tokio::task::AbortHandle,
    stall: std::time::Duration,
}

impl Producer {
    /// The next chunk; `None` at the end. A producer silent for longer than `stall` (a query
    /// stuck on a lock, a disk that hangs) is aborted, which drops its query and gives its
    /// pool connection back, and the body ends with an error.
    async fn next(&mut self) -> Option<Chunk> {
        match tokio::time::timeout(self.stall, self.rx.recv()).await {
            Ok(c) => c,
            Err(_) => {
                self.task.abort();
                tracing::warn!(
                    stall_s = self.stall.as_secs_f64(),
                    "an export stalled and was cut off"
                );
                Some(Err(std::io::Error::other(format!(
                    "the export stalled for {} s and was cut off",
                    self.stall.as_secs()
                ))))
            }
        }
    }
}

/// Runs `produce` in its own task and returns the body it streams, through a spool file. A
/// producer that sends nothing for `stall` is cut off (`--export-stall-seconds`).
pub fn spawn_body<F, Fut>(stall: std::time::Duration, produce: F) -> Body
where
    F: FnOnce(Sink) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = mpsc::channel::<Chunk>(CHANNEL_CHUNKS);
    let task = tokio::spawn(produce(Sink {
        tx,
        buf: String::with_capacity(CHUNK_BYTES + 1024),
    }))
    .abort_handle();
    let producer = Producer { rx, task, stall };
    match tempfile::tempfile().and_then(|f| Ok((f.try_clone()?, f))) {
        Ok((writer, reader)) => spool(producer, writer, reader),
        Err(e) => {
            // No spool: stream straight from the query, at the client's pace.
            tracing::warn!(error = %e, "no temporary file for an export spool");
            Body::from_stream(futures::stream::unfold(
                (producer, false),
                |(mut p, done)| async move {
                    if done {
                        return None;
                    }
                    let c = p.next().await?;
                    let failed = c.is_err();
                    Some((c, (p, failed)))
                },
            ))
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
fn spool(mut producer: Producer, writer: std::fs::File, reader: std::fs::File) -> Body {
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
                c = producer.next() => c,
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

#[cfg(test)]
mod tests {
    use super::*;

    const LONG: std::time::Duration = std::time::Duration::from_secs(60);

    #[tokio::test]
    async fn a_stalled_export_is_cut_off_and_gives_its_pool_connection_back() {
        let dir = tempfile::tempdir().unwrap();
        let pool = sqlx::sqlite::SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(std::time::Duration::from_secs(5))
            .connect_with(
                sqlx::sqlite::SqliteConnectOptions::new()
                    .filename(dir.path().join("stall.sqlite"))
                    .create_if_missing(true),
            )
            .await
            .unwrap();
        let held = pool.clone();
        let body = spawn_body(
            std::time::Duration::from_millis(300),
            |mut sink: Sink| async move {
                // The pool's only connection, then a query that never yields a row.
                let mut conn = held.acquire().await.unwrap();
                sqlx::query("SELECT 1").execute(&mut *conn).await.unwrap();
                sink.buf().push_str("a,b\r\n");
                sink.flush().await;
                std::future::pending::<()>().await;
                drop(conn);
            },
        );
        let text = tokio::time::timeout(std::time::Duration::from_secs(10), body_text(body))
            .await
            .expect("the body ended");
        assert!(
            text.is_err(),
            "a cut-off export is an aborted transfer: {text:?}"
        );
        // The connection is back in the pool: acquiring it does not time out.
        let mut conn = pool.acquire().await.expect("the connection was given back");
        sqlx::query("SELECT 1").execute(&mut *conn).await.unwrap();
    }

    async fn body_text(body: Body) -> Result<String, String> {
        let bytes = axum::body::to_bytes(body, usize::MAX)
            .await
            .map_err(|e| e.to_string())?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    #[tokio::test]
    async fn a_spooled_body_is_every_chunk_in_order() {
        let body = spawn_body(LONG, |mut sink: Sink| async move {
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
        let body = spawn_body(LONG, |mut sink: Sink| async move {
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
        let body = spawn_body(LONG, |mut sink: Sink| async move {
            sink.buf().push_str("a,b\r\n");
            sink.flush().await;
            sink.fail(anyhow::anyhow!("boom")).await;
        });
        assert!(body_text(body).await.is_err());
    }
}
