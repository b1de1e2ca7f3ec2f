//! The byte link to the autopilot: UDP (listening, the vehicle's address learnt from
//! its datagrams, or sending to a known address), TCP (re-connected when it drops) or a
//! serial port (tokio-serial: raw 8N1 at the given baud rate, re-opened when the device
//! goes away, as a USB autopilot does when it reboots, and waited for when it is not
//! there yet).
//!
//! `recv` is cancel-safe, so the gateway's loop can `select!` on it beside its ticker;
//! re-connecting happens in [`Link::maintain`], called on the ticker.

use std::io;
use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use crate::config::LinkUrl;

pub enum Link {
    UdpIn {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
    },
    UdpOut {
        socket: UdpSocket,
    },
    Tcp {
        addr: String,
        stream: Option<TcpStream>,
        next_attempt: tokio::time::Instant,
        reconnects: u64,
    },
    Serial {
        path: String,
        baud: u32,
        port: Option<SerialStream>,
        next_attempt: tokio::time::Instant,
        /// Times the device was opened (the first time included).
        opens: u64,
    },
}

/// Whether a received chunk is a whole datagram (frames never span two) or a piece of a
/// stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    Datagram,
    Stream,
}

impl Link {
    pub async fn open(url: &LinkUrl) -> io::Result<Self> {
        Ok(match url {
            LinkUrl::UdpIn(addr) => Link::UdpIn {
                socket: UdpSocket::bind(addr).await?,
                peer: None,
            },
            LinkUrl::UdpOut(addr) => {
                let socket = UdpSocket::bind("0.0.0.0:0").await?;
                socket.connect(addr).await?;
                Link::UdpOut { socket }
            }
            LinkUrl::TcpOut(addr) => Link::Tcp {
                addr: addr.clone(),
                stream: None,
                next_attempt: tokio::time::Instant::now(),
                reconnects: 0,
            },
            // Opened by `maintain`: a device that appears later (USB enumeration) is
            // waited for, not an error.
            LinkUrl::Serial { path, baud } => Link::Serial {
                path: path.clone(),
                baud: *baud,
                port: None,
                next_attempt: tokio::time::Instant::now(),
                opens: 0,
            },
        })
    }

    pub fn framing(&self) -> Framing {
        match self {
            Link::Tcp { .. } | Link::Serial { .. } => Framing::Stream,
            _ => Framing::Datagram,
        }
    }

    /// The local address (of a UDP link).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Link::UdpIn { socket, .. } | Link::UdpOut { socket } => socket.local_addr().ok(),
            Link::Tcp { .. } | Link::Serial { .. } => None,
        }
    }

    pub fn reconnects(&self) -> u64 {
        match self {
            Link::Tcp { reconnects, .. } => *reconnects,
            Link::Serial { opens, .. } => opens.saturating_sub(1),
            _ => 0,
        }
    }

    /// Bytes from the vehicle. Waits while a TCP or serial link is down; I/O errors of
    /// UDP (an ICMP "port unreachable" while the vehicle restarts) are returned and
    /// harmless.
    pub async fn recv(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Link::UdpIn { socket, peer } => {
                let (n, from) = socket.recv_from(buf).await?;
                if *peer != Some(from) {
                    tracing::info!(%from, "vehicle link from");
                    *peer = Some(from);
                }
                Ok(n)
            }
            Link::UdpOut { socket } => socket.recv(buf).await,
            Link::Tcp { stream, .. } => recv_stream(stream, buf).await,
            Link::Serial { port, .. } => recv_stream(port, buf).await,
        }
    }

    /// Sends one frame; nothing while there is nobody to send to.
    pub async fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        match self {
            Link::UdpIn { socket, peer } => match peer {
                Some(p) => socket.send_to(bytes, *p).await.map(drop),
                None => Ok(()),
            },
            Link::UdpOut { socket } => socket.send(bytes).await.map(drop),
            Link::Tcp { stream, .. } => send_stream(stream, bytes).await,
            Link::Serial { port, .. } => send_stream(port, bytes).await,
        }
    }

    /// Whether a stream link has its connection (UDP: always).
    pub fn connected(&self) -> bool {
        match self {
            Link::Tcp { stream, .. } => stream.is_some(),
            Link::Serial { port, .. } => port.is_some(),
            _ => true,
        }
    }

    /// Re-connects a TCP link or re-opens a serial port that is down, at most once a
    /// second.
    pub async fn maintain(&mut self) {
        if let Link::Serial {
            path,
            baud,
            port: port @ None,
            next_attempt,
            opens,
        } = self
        {
            let now = tokio::time::Instant::now();
            if now < *next_attempt {
                return;
            }
            *next_attempt = now + Duration::from_secs(1);
            match tokio_serial::new(&*path, *baud).open_native_async() {
                Ok(p) => {
                    tracing::info!(%path, baud = *baud, "vehicle serial port open");
                    *port = Some(p);
                    *opens += 1;
                }
                Err(e) => tracing::debug!(%path, error = %e, "vehicle serial port: not open"),
            }
            return;
        }
        if let Link::Tcp {
            addr,
            stream: stream @ None,
            next_attempt,
            reconnects,
        } = self
        {
            let now = tokio::time::Instant::now();
            if now < *next_attempt {
                return;
            }
            *next_attempt = now + Duration::from_secs(1);
            match tokio::time::timeout(Duration::from_millis(200), TcpStream::connect(&*addr)).await
            {
                Ok(Ok(s)) => {
                    let _ = s.set_nodelay(true);
                    tracing::info!(%addr, "vehicle link connected");
                    *stream = Some(s);
                    *reconnects += 1;
                }
                Ok(Err(e)) => tracing::debug!(%addr, error = %e, "vehicle link: no connection"),
                Err(_) => tracing::debug!(%addr, "vehicle link: connect timed out"),
            }
        }
    }
}

/// Bytes from a stream link (TCP, serial) while it is up; it is down (`None`) after an
/// error or the end of the stream (a closed connection, a device gone away: a
/// pseudo-terminal's other end closing gives an end of file, a USB device an error),
/// and waits while down.
async fn recv_stream<S: AsyncRead + Unpin>(
    stream: &mut Option<S>,
    buf: &mut [u8],
) -> io::Result<usize> {
    let Some(s) = stream else {
        return std::future::pending().await;
    };
    match s.read(buf).await {
        Ok(0) => {
            *stream = None;
            Err(io::ErrorKind::UnexpectedEof.into())
        }
        Ok(n) => Ok(n),
        Err(e) => {
            *stream = None;
            Err(e)
        }
    }
}

/// Writes a frame to a stream link that is up (nothing while it is down); an error takes
/// it down.
async fn send_stream<S: AsyncWrite + Unpin>(
    stream: &mut Option<S>,
    bytes: &[u8],
) -> io::Result<()> {
    let Some(s) = stream else {
        return Ok(());
    };
    let r = s.write_all(bytes).await;
    if r.is_err() {
        *stream = None;
    }
    r
}
