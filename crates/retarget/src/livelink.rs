//! Live Link Face over UDP: the packets Epic's Live Link Face iOS app sends and Unreal's Live
//! Link plugin receives (the "LiveLinkFace" source, port 11111 by default), so solved ARKit
//! weights drive a MetaHuman or any ARKit-rigged face live. Format: `docs/livelink.md`.
//!
//! Hand-written (about 60 lines): no crate implements this packet, and it is a fixed layout
//! of big-endian integers and floats.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use crate::{ARKIT_52, LIVE_LINK_ROTATIONS, RetargetError, Solved, interpolate};

/// The packet version Live Link Face writes and Unreal reads.
pub const VERSION: u8 = 6;
/// Values per packet: the 52 ARKit weights, then head yaw/pitch/roll and each eye's.
pub const VALUES: usize = ARKIT_52.len() + LIVE_LINK_ROTATIONS.len();
/// The rates Live Link Face records at.
pub const RATES: [u32; 2] = [30, 60];

/// One Live Link Face frame: who sends it, its time, and the 61 values.
#[derive(Debug, Clone, PartialEq)]
pub struct Packet<'a> {
    pub device_id: &'a str,
    pub subject: &'a str,
    /// Frame number at `fps` (the app counts from midnight; a time, not a sequence count).
    pub frame: u32,
    pub subframe: f32,
    pub fps: u32,
    pub values: &'a [f32; VALUES],
}

impl Packet<'_> {
    /// The bytes: version (u8), device id and subject (each a big-endian i32 length and UTF-8),
    /// frame (u32), subframe (f32), rate numerator and denominator (u32, u32), the value count
    /// (u8) and the values (f32); every number big-endian.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(32 + self.device_id.len() + self.subject.len() + 4 * VALUES);
        b.push(VERSION);
        for s in [self.device_id, self.subject] {
            b.extend_from_slice(&(s.len() as i32).to_be_bytes());
            b.extend_from_slice(s.as_bytes());
        }
        b.extend_from_slice(&self.frame.to_be_bytes());
        b.extend_from_slice(&self.subframe.to_be_bytes());
        b.extend_from_slice(&self.fps.to_be_bytes());
        b.extend_from_slice(&1u32.to_be_bytes());
        b.push(VALUES as u8);
        for v in self.values {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b
    }
}

/// Where and as whom frames are sent.
#[derive(Debug, Clone)]
pub struct Target {
    pub addr: SocketAddr,
    pub subject: String,
    pub device_id: String,
    pub fps: u32,
}

impl Target {
    /// `HOST:PORT` (a name is resolved once), checked: a rate of [`RATES`], names that fit.
    pub fn new(
        host_port: &str,
        subject: &str,
        device_id: &str,
        fps: u32,
    ) -> Result<Self, RetargetError> {
        let bad = |m: String| Err(RetargetError::Input(m));
        if !RATES.contains(&fps) {
            return bad(format!("Live Link rate {fps}: 30 or 60 frames per second"));
        }
        for (what, s) in [("subject", subject), ("device id", device_id)] {
            if s.is_empty() || s.len() > 256 || s.chars().any(char::is_control) {
                return bad(format!(
                    "Live Link {what} {s:?}: 1 to 256 printable characters"
                ));
            }
        }
        let addr = host_port
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| {
                RetargetError::Input(format!("--livelink {host_port:?}: not HOST:PORT"))
            })?;
        Ok(Self {
            addr,
            subject: subject.into(),
            device_id: device_id.into(),
            fps,
        })
    }

    /// A UDP socket to send from. Not connected: a connected socket reports the ICMP "port
    /// unreachable" of a receiver not (yet) listening as an error on a later send, and a
    /// stream must go on while Unreal starts, as the app's does.
    pub fn socket(&self) -> Result<UdpSocket, RetargetError> {
        let local = if self.addr.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        };
        UdpSocket::bind(local).map_err(|e| self.error(e))
    }

    fn error(&self, e: std::io::Error) -> RetargetError {
        RetargetError::Input(format!("Live Link to {}: {e}", self.addr))
    }

    fn send(&self, socket: &UdpSocket, p: &Packet) -> Result<(), RetargetError> {
        socket
            .send_to(&p.encode(), self.addr)
            .map(|_| ())
            .map_err(|e| self.error(e))
    }
}

/// The frame number at `fps` of the time of day now (UTC), as the app stamps its frames.
pub fn frame_of_day(fps: u32) -> u32 {
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    ((since.as_secs() % 86_400) * fps as u64
        + since.subsec_nanos() as u64 * fps as u64 / 1_000_000_000) as u32
}

/// What a [`stream`] sent: the first frame's number, and how late each packet left against
/// the audio's clock (the sender's share of the frame-time jitter a receiver sees).
#[derive(Debug, Clone, PartialEq)]
pub struct Sent {
    pub first: u32,
    pub frames: usize,
    /// Milliseconds each packet left after its due time, sorted.
    late_ms: Vec<f64>,
}

impl Sent {
    /// The `q` quantile (0–1) of the lateness in milliseconds (0 when nothing was sent).
    pub fn late_ms(&self, q: f64) -> f64 {
        let n = self.late_ms.len();
        if n == 0 {
            return 0.0;
        }
        self.late_ms[((n as f64 * q) as usize).min(n - 1)]
    }

    /// The most any packet was late, in milliseconds.
    pub fn max_late_ms(&self) -> f64 {
        self.late_ms.last().copied().unwrap_or(0.0)
    }
}

/// Sends `solved` (already at the target's rate: [`Solved::resampled`]) as one packet per
/// frame at the audio's clock: frame `i` leaves `i / fps` seconds after the first, each
/// stamped with the first frame's number plus `i`.
pub fn stream(solved: &Solved, target: &Target) -> Result<Sent, RetargetError> {
    let socket = target.socket()?;
    // Every packet's values before the clock starts: frame 0 must not wait for them.
    let frames = solved.live_link_values()?;
    let first = frame_of_day(target.fps);
    let start = Instant::now();
    let period = Duration::from_secs(1) / target.fps;
    let mut late_ms = Vec::with_capacity(frames.len());
    for (i, values) in frames.iter().enumerate() {
        let due = start + period * i as u32;
        wait_until(due);
        let p = Packet {
            device_id: &target.device_id,
            subject: &target.subject,
            frame: first.wrapping_add(i as u32),
            subframe: 0.0,
            fps: target.fps,
            values,
        };
        target.send(&socket, &p)?;
        late_ms.push(due.elapsed().as_secs_f64() * 1e3);
    }
    late_ms.sort_by(f64::total_cmp);
    Ok(Sent {
        first,
        frames: frames.len(),
        late_ms,
    })
}

/// Sleeps to `deadline`, the last millisecond spun: the OS's sleep overshoots by up to a
/// millisecond or two, the frame-time jitter the stream must stay under.
fn wait_until(deadline: Instant) {
    let spin = Duration::from_millis(1);
    let now = Instant::now();
    if deadline > now + spin {
        std::thread::sleep(deadline - now - spin);
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}

/// Live Link frames of a live stream (the server's WebSocket stream): weights at `from` fps
/// arrive a few frames at a time, and each frame at the target's rate is sent as soon as the
/// two input frames around its time are known, stamped on the audio's clock. The frames sent
/// over a whole stream are those of [`Solved::resampled`] on all its weights.
pub struct Live {
    target: Target,
    socket: UdpSocket,
    index: Vec<Option<usize>>,
    from: f64,
    inputs: Vec<Vec<f32>>,
    sent: usize,
    first: u32,
}

impl Live {
    /// For targets named `names` (some of them ARKit names) whose weights come at `from` fps.
    pub fn new(target: &Target, names: &[String], from: f64) -> Result<Self, RetargetError> {
        let index = crate::arkit_columns(names)?;
        Ok(Self {
            socket: target.socket()?,
            target: target.clone(),
            index,
            from,
            inputs: Vec::new(),
            sent: 0,
            first: frame_of_day(target.fps),
        })
    }

    /// Takes the next input frames; sends every output frame now known (all that remain at
    /// `end`). Returns how many were sent.
    pub fn push(&mut self, frames: &[Vec<f32>], end: bool) -> Result<usize, RetargetError> {
        self.inputs.extend_from_slice(frames);
        if self.inputs.is_empty() {
            return Ok(0);
        }
        let to = self.target.fps as f64;
        let known = |k: usize| (k as f64 * self.from / to).floor() as usize + 1 < self.inputs.len();
        let total = crate::resampled_len(self.inputs.len(), self.from, to);
        let before = self.sent;
        while self.sent < total && (end || known(self.sent)) {
            let w = interpolate(&self.inputs, self.from, to, self.sent);
            let values = crate::live_link_row(&self.index, &w);
            let p = Packet {
                device_id: &self.target.device_id,
                subject: &self.target.subject,
                frame: self.first.wrapping_add(self.sent as u32),
                subframe: 0.0,
                fps: self.target.fps,
                values: &values,
            };
            self.target.send(&self.socket, &p)?;
            self.sent += 1;
        }
        Ok(self.sent - before)
    }
}
