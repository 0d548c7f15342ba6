//! What the server's test binaries share: one tiny run, a server on a free port, and a
//! minimal HTTP/1.1 client.
#![allow(dead_code)] // each test binary uses a part

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub struct Fixture {
    _dir: tempfile::TempDir,
    pub run: PathBuf,
}

pub fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

pub fn clip_audio() -> PathBuf {
    data().join("synthetic_talking_corpus/audio/MS01_front_angry_level1_026.flac")
}

/// One tiny run for every test of a binary.
pub fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let runs = dir.path().join("runs");
        let run = vqface::train::train(&tiny_run(&runs)).unwrap();
        Fixture { _dir: dir, run }
    })
}

mod tiny;
pub use tiny::tiny_run;

/// Starts a server on a free port; returns its address.
pub fn start(mut config: server::Config) -> SocketAddr {
    config.addr = "127.0.0.1:0".parse().unwrap();
    server::spawn(config).unwrap()
}

pub struct Reply {
    pub status: u16,
    pub headers: String,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
}

/// A minimal HTTP/1.1 client (one request per connection).
/// `POST /v1/generate?QUERY` with `audio` as the body.
pub fn generate(addr: SocketAddr, query: &str, audio: &[u8]) -> Reply {
    http(addr, "POST", &format!("/v1/generate?{query}"), audio)
}

pub fn http(addr: SocketAddr, method: &str, path: &str, body: &[u8]) -> Reply {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .unwrap();
    let _ = s.write_all(body);
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header block");
    let headers = String::from_utf8_lossy(&raw[..split]).to_string();
    let status = headers[9..12].parse().unwrap();
    Reply {
        status,
        headers,
        body: raw[split + 4..].to_vec(),
    }
}

pub fn enc(s: &str) -> String {
    form_urlencoded::byte_serialize(s.as_bytes()).collect()
}

/// 16 kHz samples as the stream's binary messages carry them: little-endian PCM16.
pub fn pcm16(samples: &[f32]) -> Vec<u8> {
    samples
        .iter()
        .flat_map(|&x| audio::to_i16(x).to_le_bytes())
        .collect()
}
