//! The HTTP/1.1 accept loop: one task per connection, drained on shutdown.
//!
//! This is what `axum::serve` does, with one difference: hyper enforces a
//! header read timeout only when its connection builder has a timer, and
//! `axum::serve` gives no access to that builder. Without it, a client that
//! opens connections and sends its headers a byte at a time (slowloris), or
//! not at all, holds a socket and a task each for as long as it likes.
//!
//! hyper starts that timer whenever it waits for a request head, so it also
//! closes a keep-alive connection idle for that long. A response being
//! streamed (server-sent events) is not waiting for a head and is not cut.
//! A late head gets no answer, the connection is just closed: hyper has no
//! request to answer yet.
//!
//! A head hyper cannot parse (a bad request line, header or `Content-Length`,
//! more than [`limits::MAX_HEADERS`] headers, a head over
//! [`limits::MAX_HEAD_BYTES`]) never reaches axum: hyper answers it itself,
//! 400/414/431 with an empty body, and closes. hyper 1.x has no hook for that
//! answer, so [`Answering`] recognises it on its way to the socket and puts
//! the API's `{"error": {…}}` answer in its place.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::Router;
use axum::http::StatusCode;
use hyper::rt::{Read, ReadBufCursor, Write};
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::watch;

use super::error::ApiError;
use super::limits;
use super::wait_shutdown;

/// Serves `app` on `listener` until `stop` says shutdown; then stops
/// accepting, closes the listener, lets every connection finish its request
/// in flight (at most `grace`) and returns.
pub(crate) async fn serve(
    listener: TcpListener,
    app: Router,
    header_read_timeout: Duration,
    mut stop: watch::Receiver<bool>,
    grace: Duration,
) {
    let mut builder = http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(header_read_timeout)
        .max_headers(limits::MAX_HEADERS)
        .max_buf_size(limits::MAX_HEAD_BYTES);
    let graceful = GracefulShutdown::new();
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _peer)) => stream,
                Err(e) => {
                    accept_failed(e).await;
                    continue;
                }
            },
            _ = wait_shutdown(&mut stop) => break,
        };
        let service = TowerToHyperService::new(app.clone());
        let conn =
            graceful.watch(builder.serve_connection(Answering::new(TokioIo::new(stream)), service));
        tokio::spawn(async move {
            // A connection's error is its client's (reset, late or malformed
            // head) and hyper answered it where it could: nothing to report.
            let _ = conn.await;
        });
    }
    drop(listener);
    // Connections still busy after the grace are dropped with the runtime.
    let _ = tokio::time::timeout(grace, graceful.shutdown()).await;
}

/// As `axum::serve` does: a connection that failed before it was accepted is
/// the client's business; anything else (typically EMFILE, out of file
/// descriptors) is logged and retried after a second, since spinning on it
/// would only burn the core that the open connections need to finish.
async fn accept_failed(e: io::Error) {
    if matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    ) {
        return;
    }
    tracing::warn!("accepting a connection: {e}");
    tokio::time::sleep(Duration::from_secs(1)).await;
}

/// hyper's own answer to a head it could not parse, as hyper 1.x writes it
/// (`Server::on_error`, then `write_head` without a body): exactly a head,
/// 400, 414 or 431, with `connection: close` and `content-length: 0`. The
/// API never answers an error without a body, so nothing else matches.
fn hyper_refusal(buf: &[u8]) -> Option<StatusCode> {
    let rest = buf.strip_prefix(b"HTTP/1.1 ")?;
    let status = StatusCode::from_bytes(rest.get(..3)?).ok()?;
    if ![
        StatusCode::BAD_REQUEST,
        StatusCode::URI_TOO_LONG,
        StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
    ]
    .contains(&status)
    {
        return None;
    }
    let has = |needle: &[u8]| buf.windows(needle.len()).any(|w| w == needle);
    let whole_head =
        buf.ends_with(b"\r\n\r\n") && buf.windows(4).filter(|w| w == b"\r\n\r\n").count() == 1;
    (whole_head && has(b"\r\nconnection: close\r\n") && has(b"\r\ncontent-length: 0\r\n"))
        .then_some(status)
}

/// The API's answer in place of hyper's `status`: the same status, the
/// contract's error body, and the connection closed.
fn api_refusal(status: StatusCode) -> Vec<u8> {
    let (code, message) = match status {
        StatusCode::URI_TOO_LONG => (
            "uri_too_long",
            format!("the URL is longer than {} bytes", limits::MAX_URL_BYTES),
        ),
        StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE => (
            "request_head_too_large",
            format!(
                "the request line and headers must be at most {} bytes and {} headers",
                limits::MAX_HEAD_BYTES,
                limits::MAX_HEADERS
            ),
        ),
        _ => (
            "malformed_request",
            "the request line, a header or Content-Length is not valid HTTP/1.1".to_owned(),
        ),
    };
    let body = ApiError::new(status, code, message).body().to_string();
    format!(
        "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        status.as_str(),
        status.canonical_reason().unwrap_or(""),
        body.len()
    )
    .into_bytes()
}

/// A connection's socket as hyper sees it, but for hyper's answer to a head
/// it could not parse, which is replaced by [`api_refusal`]. That answer is
/// the last thing hyper writes on a connection, and it is written alone
/// (hyper's head buffer), so it is recognised at the start of a write.
struct Answering<T> {
    inner: T,
    /// The replacement answer and how much of it is written; once set,
    /// whatever hyper writes after it is dropped.
    replacement: Option<(Vec<u8>, usize)>,
}

impl<T> Answering<T> {
    fn new(inner: T) -> Self {
        Self {
            inner,
            replacement: None,
        }
    }
}

impl<T: Write + Unpin> Answering<T> {
    /// Writes what is left of the replacement; ready when all of it is.
    fn poll_replacement(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let Some((bytes, done)) = &mut self.replacement else {
            return Poll::Ready(Ok(()));
        };
        while *done < bytes.len() {
            match std::task::ready!(Pin::new(&mut self.inner).poll_write(cx, &bytes[*done..])) {
                Ok(0) => return Poll::Ready(Err(io::ErrorKind::WriteZero.into())),
                Ok(n) => *done += n,
                Err(e) => return Poll::Ready(Err(e)),
            }
        }
        Poll::Ready(Ok(()))
    }

    /// When `buf` is hyper's refusal: replaces it (hyper is told it is
    /// written; the replacement goes out on the next flush).
    fn replaced(&mut self, buf: &[u8]) -> bool {
        if self.replacement.is_some() {
            return true;
        }
        match hyper_refusal(buf) {
            Some(status) => {
                self.replacement = Some((api_refusal(status), 0));
                true
            }
            None => false,
        }
    }
}

impl<T: Read + Unpin> Read for Answering<T> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: ReadBufCursor<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl<T: Write + Unpin> Write for Answering<T> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.replaced(buf) {
            return Poll::Ready(Ok(buf.len()));
        }
        Pin::new(&mut this.inner).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        // The refusal is a buffer of its own: what precedes it (the end of
        // an earlier answer) goes out first, as it is.
        let at = bufs
            .iter()
            .position(|b| this.replacement.is_some() || hyper_refusal(b).is_some());
        match at {
            Some(0) => {
                let first = &bufs[0];
                this.replaced(first);
                Poll::Ready(Ok(first.len()))
            }
            Some(i) => Pin::new(&mut this.inner).poll_write_vectored(cx, &bufs[..i]),
            None => Pin::new(&mut this.inner).poll_write_vectored(cx, bufs),
        }
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_replacement(cx))?;
        Pin::new(&mut this.inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        std::task::ready!(this.poll_replacement(cx))?;
        Pin::new(&mut this.inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hypers_refusals_are_recognised_and_nothing_else() {
        let hyper = b"HTTP/1.1 431 Request Header Fields Too Large\r\nconnection: close\r\n\
                      content-length: 0\r\ndate: Wed, 16 Dec 2026 18:20:10 GMT\r\n\r\n";
        assert_eq!(
            hyper_refusal(hyper),
            Some(StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE)
        );
        let bad = b"HTTP/1.1 400 Bad Request\r\nconnection: close\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(hyper_refusal(bad), Some(StatusCode::BAD_REQUEST));
        // The API's own answers: a body, another status, or keep-alive.
        let api = b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\n\
                    content-length: 20\r\n\r\n";
        assert_eq!(hyper_refusal(api), None);
        let not_found = b"HTTP/1.1 404 Not Found\r\nconnection: close\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(hyper_refusal(not_found), None);
        let open = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(hyper_refusal(open), None);
        // A head followed by anything is not hyper's (it writes none).
        let mut more = bad.to_vec();
        more.extend_from_slice(b"{}");
        assert_eq!(hyper_refusal(&more), None);
    }

    #[test]
    fn the_replacement_is_the_contracts_error() {
        let bytes = api_refusal(StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE);
        let text = String::from_utf8(bytes).unwrap();
        let (head, body) = text.split_once("\r\n\r\n").unwrap();
        assert!(head.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"));
        assert!(head.contains(&format!("content-length: {}", body.len())));
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["error"]["code"], "request_head_too_large");
        assert!(v["error"]["field"].is_null());
        assert!(
            v["error"]["message"]
                .as_str()
                .unwrap()
                .contains("and 100 headers")
        );
    }
}
