//! The live view's front door: the WebSocket subprotocols of every Foxglove viewer.
//!
//! The `foxglove` crate's server negotiates `foxglove.sdk.v1` (and `foxglove.sdk.v1.1`) and
//! answers HTTP 400 to a client that offers neither. Older viewers (Lichtblick up to 1.21,
//! Foxglove Studio before the SDK, the `@foxglove/ws-protocol` client) offer only
//! `foxglove.websocket.v1`, the same protocol under its earlier name: the messages of
//! `foxglove.sdk.v1` are those of ws-protocol's `foxglove.websocket.v1` spec. So the live
//! view listens here, and passes each connection to the crate's server on loopback. A
//! client that offers an `sdk` name goes through untouched. One that offers only
//! `foxglove.websocket.v1` has that header rewritten to `foxglove.sdk.v1` on the way in,
//! and the server's answer rewritten back on the way out (the handshake's accept key
//! depends only on the client's key, not on the subprotocol). After the handshake the
//! bytes pass both ways as they are.

//!
//! It also holds the door against misuse: at most [`MAX_CLIENTS`] connections at once
//! (the newest beyond them is closed at once), a handshake must arrive within
//! [`HANDSHAKE`], a client that takes no data for [`STALLED`] is dropped, the socket
//! buffers on both sides are [`SOCKET_BUFFER`] bytes (the crate's own bounded queue per
//! client then drops what a slow client cannot take), and an error of `accept` (out of
//! file descriptors) is logged and waited out, never the end of the door.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::Semaphore;

/// The subprotocol older viewers offer.
pub const WEBSOCKET_V1: &str = "foxglove.websocket.v1";
/// The one the crate's server takes in its place.
const SDK_V1: &str = "foxglove.sdk.v1";
/// The longest HTTP head read; a handshake is a few hundred bytes.
const MAX_HEAD: usize = 16 * 1024;
/// The most connections served at once (viewers of one run; ours).
pub const MAX_CLIENTS: usize = 32;
/// How long a client has to send its whole handshake (ours).
pub const HANDSHAKE: Duration = Duration::from_secs(5);
/// How long a client may take no data before it is dropped (ours).
pub const STALLED: Duration = Duration::from_secs(10);
/// The kernel's send and receive buffers of each socket (ours).
pub const SOCKET_BUFFER: usize = 64 * 1024;

/// Listens on `addr` and forwards each connection to the server at `inner`. Returns where
/// it listens (the port chosen, when `addr`'s is 0).
pub async fn front(addr: SocketAddr, inner: SocketAddr) -> Result<SocketAddr> {
    let listener = TcpListener::bind(addr).await.with_context(|| format!("cannot serve Foxglove on {addr}"))?;
    let at = listener.local_addr()?;
    let slots = Arc::new(Semaphore::new(MAX_CLIENTS));
    let refused = Arc::new(AtomicU64::new(0));
    tokio::spawn(async move {
        let mut failures = 0u64;
        loop {
            let client = match listener.accept().await {
                Ok((client, _)) => client,
                Err(e) => {
                    failures += 1;
                    if failures.is_power_of_two() {
                        tracing::warn!("foxglove: accept failed ({failures} times so far): {e}; retrying");
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            let Ok(slot) = slots.clone().try_acquire_owned() else {
                let n = refused.fetch_add(1, Ordering::Relaxed) + 1;
                if n.is_power_of_two() {
                    tracing::warn!("foxglove: {MAX_CLIENTS} viewers connected; refused the newest ({n} so far)");
                }
                drop(client);
                continue;
            };
            tokio::spawn(async move {
                if let Err(e) = pass(client, inner).await {
                    tracing::debug!("foxglove connection: {e:#}");
                }
                drop(slot);
            });
        }
    });
    Ok(at)
}

/// One connection: the request head (rewritten where it must be), the response head (the
/// same), then everything else both ways.
async fn pass(mut client: TcpStream, inner: SocketAddr) -> Result<()> {
    let sock = socket2::SockRef::from(&client);
    sock.set_send_buffer_size(SOCKET_BUFFER)?;
    sock.set_recv_buffer_size(SOCKET_BUFFER)?;
    let (head, rest) = tokio::time::timeout(HANDSHAKE, read_head(&mut client))
        .await
        .map_err(|_| anyhow::anyhow!("no handshake within {HANDSHAKE:?}"))??;
    let (head, renamed) = rename_offer(&head);
    let socket = TcpSocket::new_v4()?;
    socket.set_recv_buffer_size(SOCKET_BUFFER as u32)?;
    socket.set_send_buffer_size(SOCKET_BUFFER as u32)?;
    let mut server = socket.connect(inner).await?;
    server.write_all(&head).await?;
    server.write_all(&rest).await?;
    let (reply, rest) = tokio::time::timeout(HANDSHAKE, read_head(&mut server))
        .await
        .map_err(|_| anyhow::anyhow!("the server gave no handshake within {HANDSHAKE:?}"))??;
    let reply = if renamed { rename_answer(&reply) } else { reply };
    client.write_all(&reply).await?;
    client.write_all(&rest).await?;
    let (mut cr, mut cw) = client.into_split();
    let (mut sr, mut sw) = server.into_split();
    let up = tokio::io::copy(&mut cr, &mut sw);
    let down = async {
        let mut buf = vec![0u8; 16 * 1024];
        loop {
            let n = sr.read(&mut buf).await?;
            if n == 0 {
                return Ok::<(), anyhow::Error>(());
            }
            tokio::time::timeout(STALLED, cw.write_all(&buf[..n]))
                .await
                .map_err(|_| anyhow::anyhow!("a client took nothing for {STALLED:?}; dropped"))??;
        }
    };
    tokio::select! {
        r = up => { r?; }
        r = down => { r?; }
    }
    Ok(())
}

/// Reads up to the end of an HTTP head (`\r\n\r\n`): the head, and what came after it.
async fn read_head(s: &mut TcpStream) -> Result<(Vec<u8>, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(i + 4);
            return Ok((buf, rest));
        }
        anyhow::ensure!(buf.len() <= MAX_HEAD, "an HTTP head over {MAX_HEAD} bytes");
        let n = s.read(&mut chunk).await?;
        anyhow::ensure!(n > 0, "closed during the handshake");
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// The subprotocols a head's `Sec-WebSocket-Protocol` lines offer.
fn offered(head: &str) -> Vec<String> {
    head.split("\r\n")
        .filter_map(|l| l.split_once(':'))
        .filter(|(k, _)| k.trim().eq_ignore_ascii_case("sec-websocket-protocol"))
        .flat_map(|(_, v)| v.split(',').map(|p| p.trim().to_string()).collect::<Vec<_>>())
        .collect()
}

/// A request that offers `foxglove.websocket.v1` and no `sdk` name, with its subprotocol
/// lines replaced by one offering `foxglove.sdk.v1`; any other request as it is. The flag
/// says whether it was rewritten.
pub fn rename_offer(head: &[u8]) -> (Vec<u8>, bool) {
    let Ok(text) = std::str::from_utf8(head) else { return (head.to_vec(), false) };
    let offers = offered(text);
    if !offers.iter().any(|p| p == WEBSOCKET_V1) || offers.iter().any(|p| p.starts_with("foxglove.sdk.")) {
        return (head.to_vec(), false);
    }
    (replace_protocol(text, SDK_V1).into_bytes(), true)
}

/// The server's answer with its subprotocol named as the client asked.
pub fn rename_answer(head: &[u8]) -> Vec<u8> {
    match std::str::from_utf8(head) {
        Ok(text) if offered(text).iter().any(|p| p == SDK_V1) => replace_protocol(text, WEBSOCKET_V1).into_bytes(),
        _ => head.to_vec(),
    }
}

/// The head with every `Sec-WebSocket-Protocol` line dropped and one naming `p` put after
/// the first line.
fn replace_protocol(text: &str, p: &str) -> String {
    let mut lines: Vec<&str> = text.split("\r\n").collect();
    lines.retain(|l| !l.split_once(':').is_some_and(|(k, _)| k.trim().eq_ignore_ascii_case("sec-websocket-protocol")));
    let line = format!("Sec-WebSocket-Protocol: {p}");
    let mut out: Vec<&str> = vec![lines[0], &line];
    out.extend(&lines[1..]);
    out.join("\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQ: &str = "GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
        Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";

    #[test]
    fn only_an_offer_without_an_sdk_name_is_renamed() {
        let req = |p: &str| format!("{REQ}sec-websocket-protocol: {p}\r\n\r\n");
        let (out, renamed) = rename_offer(req(WEBSOCKET_V1).as_bytes());
        assert!(renamed);
        let out = String::from_utf8(out).unwrap();
        assert_eq!(offered(&out), [SDK_V1]);
        assert!(out.ends_with("\r\n\r\n") && out.starts_with("GET / HTTP/1.1\r\n"), "{out:?}");
        assert!(out.contains("Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"));
        for p in ["foxglove.sdk.v1", "foxglove.websocket.v1, foxglove.sdk.v1", "foxglove.sdk.v1.1", "other"] {
            let (out, renamed) = rename_offer(req(p).as_bytes());
            assert!(!renamed, "{p}");
            assert_eq!(out, req(p).as_bytes());
        }
        let answer = "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        assert_eq!(offered(&String::from_utf8(rename_answer(answer.as_bytes())).unwrap()), [WEBSOCKET_V1]);
    }
}
