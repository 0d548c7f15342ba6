//! `cli serve`: the HTTP + streaming server and the browser studio.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;

use crate::args::{RunArgs, WindowArgs};

/// The `cli serve` flags; their defaults are `Config::for_run`'s (a test checks).
#[derive(clap::Args, Debug, Clone)]
pub struct ServeArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Address to listen on; localhost unless told otherwise.
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// FLAME model for .glb / vertices (default: the synthetic head in data/).
    #[arg(long)]
    flame: Option<PathBuf>,
    /// Model threads, each with its own copy of the run (each already uses every core).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Jobs waiting beyond the running ones before requests get 503.
    #[arg(long, default_value_t = 8)]
    queue: usize,
    /// Largest request body in bytes.
    #[arg(long, default_value_t = 20 * 1024 * 1024)]
    max_body: usize,
    /// Longest audio, offline or streamed, in seconds.
    #[arg(long, default_value_t = 120.0)]
    max_audio_s: f64,
    /// Seconds a request may wait and run before 504.
    #[arg(long, default_value_t = 60.0)]
    timeout_s: f64,
    /// Seconds a client may take to send a request's headers, and again its body, before
    /// the connection is closed (headers) or answered 408 (body): a client that sends a few
    /// bytes and stops holds nothing for long.
    #[arg(long, default_value_t = 10.0)]
    body_timeout_s: f64,
    /// Seconds a WebSocket stream may stay silent (no message while the server waits for
    /// one) before it is closed with an error.
    #[arg(long, default_value_t = 10.0)]
    idle_timeout_s: f64,
    /// Request bodies read at once (each up to --max-body); more get 503 once their body
    /// has been read and discarded.
    #[arg(long, default_value_t = 64)]
    max_uploads: usize,
    /// WebSocket streams open at once; more are closed at once with code 1013 and a reason.
    #[arg(long, default_value_t = 16)]
    max_streams: usize,
    /// Largest answer in MiB: `format=json&verts=1` grows with the audio (110 s answered
    /// 836 MB); larger answers are refused with 413 before they are made.
    #[arg(long, default_value_t = 128)]
    max_response_mib: usize,
    /// TCP connections open at once; more are closed on arrival.
    #[arg(long, default_value_t = 512)]
    max_connections: usize,
    /// Offline windowing (as `cli generate`).
    #[command(flatten)]
    windowing: WindowArgs,
    /// Streaming windowing: the look-ahead is between overlap + 3 and window + 2 frames.
    #[arg(long, default_value_t = 32)]
    stream_window: usize,
    #[arg(long, default_value_t = 8)]
    stream_overlap: usize,
    /// A rig's blendshape targets (OBJ folder or .glb, the FLAME model's topology): JSON
    /// answers and streamed frames then carry its weights.
    #[arg(long)]
    targets: Option<PathBuf>,
    /// Also drive Unreal's Live Link from every WebSocket stream (and so the studio's live
    /// mode): the ARKit weights of --targets, UDP to HOST:PORT in the Live Link Face app's
    /// format (docs/livelink.md), each frame as soon as it is final.
    #[arg(long, value_name = "HOST:PORT")]
    livelink: Option<String>,
    #[arg(long, default_value = vqface::generate::LIVELINK_NAME)]
    livelink_subject: String,
    #[arg(long, default_value = vqface::generate::LIVELINK_NAME)]
    livelink_device_id: String,
    /// Live Link frame rate: 30 or 60.
    #[arg(long, default_value_t = vqface::generate::LIVELINK_FPS)]
    livelink_fps: u32,
}

impl From<ServeArgs> for server::Config {
    fn from(a: ServeArgs) -> Self {
        Self {
            run: a.run.into(),
            addr: a.addr,
            flame: a.flame,
            workers: a.workers,
            queue: a.queue,
            max_body: a.max_body,
            max_audio_s: a.max_audio_s,
            timeout_s: a.timeout_s,
            body_timeout_s: a.body_timeout_s,
            idle_timeout_s: a.idle_timeout_s,
            max_uploads: a.max_uploads,
            max_streams: a.max_streams,
            max_response_mib: a.max_response_mib,
            max_connections: a.max_connections,
            windowing: a.windowing.into(),
            stream_window: a.stream_window,
            stream_overlap: a.stream_overlap,
            targets: a.targets,
            livelink: a.livelink,
            livelink_subject: a.livelink_subject,
            livelink_device_id: a.livelink_device_id,
            livelink_fps: a.livelink_fps,
        }
    }
}

pub fn run(a: ServeArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(server::serve(a.into()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::parse;

    /// The flags' defaults and the library's are one set of values.
    #[test]
    fn only_a_run_is_the_default_config() {
        let a = parse::<ServeArgs>(&["serve", "--run", "r"]);
        assert_eq!(server::Config::from(a), server::Config::for_run("r".into()));
    }
}
