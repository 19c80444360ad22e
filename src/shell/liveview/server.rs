//! Stage 3: the server thread's accept loop and one task per viewer (the WebSocket handshake
//! with subprotocol negotiation, a reader applying its requests, a writer draining its outbox),
//! and the drain on closing.

use super::hub::{lock, Hub, Viewer};
use super::SUBPROTOCOLS;
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::Message;

/// Connections beyond the viewer limit that may be in their handshake at once (each is told
/// why it is turned away); more are closed without a word, so a flood costs bounded memory.
const MAX_TURNING_AWAY: usize = 1024;

/// Accepts viewers until closing; then lets them drain for up to `drain` and closes them.
pub(super) async fn serve(
    listener: std::net::TcpListener,
    hub: Arc<Hub>,
    mut closing: tokio::sync::watch::Receiver<bool>,
    drain: Duration,
) {
    let Ok(listener) = tokio::net::TcpListener::from_std(listener) else {
        return;
    };
    let mut tasks = tokio::task::JoinSet::new();
    let for_viewers = closing.clone();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                match accepted {
                    Ok((stream, addr)) => {
                        // Connections that have ended are let go of (a long run sees many).
                        while tasks.try_join_next().is_some() {}
                        let admitted = hub.enter();
                        if !admitted && tasks.len() >= hub.max_viewers() + MAX_TURNING_AWAY {
                            // Enough are being told already: this one is closed unanswered.
                            continue;
                        }
                        let _ = stream.set_nodelay(true);
                        limit_send_buffer(&stream);
                        let (hub, closing) = (hub.clone(), for_viewers.clone());
                        tasks.spawn(async move {
                            connection(stream, addr, &hub, closing, admitted).await;
                            if admitted {
                                hub.exit();
                            }
                        });
                    }
                    // Out of descriptors, say: try again shortly rather than spin.
                    Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                }
            }
            _ = closing.wait_for(|c| *c) => break,
        }
    }
    drop(listener);
    let _ = tokio::time::timeout(drain, async { while tasks.join_next().await.is_some() {} }).await;
    tasks.shutdown().await;
    // Viewers cut off by the deadline: their unsent messages are lost.
    for v in lock(&hub.viewers).iter() {
        v.leave();
    }
}

/// Bytes the kernel may hold for a viewer (it doubles what is asked). Fixed rather than
/// autotuned (up to megabytes): a stalled viewer's backlog then waits in its outbox, where it is
/// bounded and counted, instead of unseen in the kernel. 256 KiB is still far more than the
/// bench's traffic (about 1.5 MB/s) needs on a local network.
const SEND_BUFFER_BYTES: usize = 128 << 10;

fn limit_send_buffer(stream: &tokio::net::TcpStream) {
    // setsockopt(SO_SNDBUF) through socket2's safe wrapper; a refusal leaves the default.
    let _ = socket2::SockRef::from(stream).set_send_buffer_size(SEND_BUFFER_BYTES);
}

/// One viewer's connection: the handshake, then its reader and writer until either ends. One
/// not `admitted` (the view has its most viewers) is turned away in the handshake, told why.
async fn connection(
    stream: tokio::net::TcpStream,
    addr: SocketAddr,
    hub: &Arc<Hub>,
    mut closing: tokio::sync::watch::Receiver<bool>,
    admitted: bool,
) {
    let max_viewers = hub.max_viewers();
    let negotiate = |req: &Request, mut res: Response| -> Result<Response, ErrorResponse> {
        if !admitted {
            let mut e = ErrorResponse::new(Some(format!(
                "launchbench live view: {max_viewers} viewers are connected, the most it serves; try again when one has left"
            )));
            *e.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::SERVICE_UNAVAILABLE;
            return Err(e);
        }
        let offered: Vec<String> = req
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .flat_map(|h| h.to_str().unwrap_or_default().split(','))
            .map(|s| s.trim().to_string())
            .collect();
        match SUBPROTOCOLS.iter().find(|p| offered.iter().any(|o| o == *p)) {
            Some(p) => {
                res.headers_mut()
                    .insert("sec-websocket-protocol", HeaderValue::from_static(p));
                Ok(res)
            }
            None => {
                let mut e = ErrorResponse::new(Some(format!(
                    "launchbench live view: speaks {} (open it in Foxglove: Open connection, Foxglove WebSocket)",
                    SUBPROTOCOLS.join(" or ")
                )));
                *e.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
                Err(e)
            }
        }
    };
    // Viewers send only small JSON requests; a stalled handshake is dropped.
    let config = WebSocketConfig::default().max_message_size(Some(1 << 20));
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(stream, negotiate, Some(config));
    let Ok(Ok(ws)) = tokio::time::timeout(Duration::from_secs(10), handshake).await else {
        return;
    };
    let viewer = Arc::new(Viewer::new(addr));
    hub.join(viewer.clone());
    let (mut sink, mut stream) = ws.split();
    let reader = async {
        while let Some(Ok(m)) = stream.next().await {
            match m {
                Message::Text(t) => viewer.on_text(hub, &t),
                Message::Close(_) => break,
                _ => {}
            }
        }
    };
    let writer = async {
        loop {
            match viewer.next() {
                Some((m, is_data)) => {
                    if sink.send(m).await.is_err() {
                        return;
                    }
                    if is_data {
                        viewer.delivered();
                    }
                }
                // Drained after closing: say goodbye.
                None if *closing.borrow() => {
                    let _ = sink.send(Message::Close(None)).await;
                    return;
                }
                None => {
                    tokio::select! {
                        _ = viewer.wake.notified() => {}
                        _ = closing.changed() => {}
                    }
                }
            }
        }
    };
    tokio::select! {
        _ = reader => {}
        _ = writer => {}
    }
    viewer.leave();
}
