//! Live Link Face over UDP, received on loopback by a listener whose decoder is written here
//! from the format description (docs/livelink.md), not taken from the sender.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use retarget::livelink::{self, Target};
use retarget::{ARKIT_52, Solved};

/// One received packet, decoded by hand: (frame, subframe, fps, denominator, values).
struct Received {
    device: String,
    subject: String,
    frame: u32,
    subframe: f32,
    rate: (u32, u32),
    values: Vec<f32>,
    at: Instant,
}

/// A reader over a packet's bytes.
struct Cursor<'a>(&'a [u8], usize);

impl Cursor<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        let s = &self.0[self.1..self.1 + n];
        self.1 += n;
        s
    }
    fn u32(&mut self) -> u32 {
        u32::from_be_bytes(self.take(4).try_into().unwrap())
    }
    fn f32(&mut self) -> f32 {
        f32::from_be_bytes(self.take(4).try_into().unwrap())
    }
    fn string(&mut self) -> String {
        let n = i32::from_be_bytes(self.take(4).try_into().unwrap()) as usize;
        String::from_utf8(self.take(n).to_vec()).unwrap()
    }
}

fn decode(b: &[u8], at: Instant) -> Received {
    let mut c = Cursor(b, 0);
    assert_eq!(c.take(1)[0], 6, "packet version");
    let device = c.string();
    let subject = c.string();
    let frame = c.u32();
    let subframe = c.f32();
    let rate = (c.u32(), c.u32());
    let count = c.take(1)[0] as usize;
    assert_eq!(count, 61, "52 ARKit weights and 9 rotations");
    let values = (0..count).map(|_| c.f32()).collect();
    assert_eq!(c.1, b.len(), "nothing after the values");
    Received {
        device,
        subject,
        frame,
        subframe,
        rate,
        values,
        at,
    }
}

/// `seconds` of weights at 25 fps over the ARKit names (each name its own curve, so a value
/// in the wrong column is seen), in a scrambled target order.
fn solved(seconds: f64) -> Solved {
    let frames = (seconds * 25.0) as usize;
    let mut names: Vec<String> = ARKIT_52.iter().map(|s| s.to_string()).collect();
    names.reverse();
    let weights = (0..frames)
        .map(|f| {
            (0..names.len())
                .map(|k| (0.5 + 0.5 * ((f as f32) * 0.07 + k as f32).sin()).clamp(0.0, 1.0))
                .collect()
        })
        .collect();
    Solved {
        names,
        fps: 25.0,
        frames,
        weights,
        rms_error: 0.0,
        max_frame_error: 0.0,
    }
}

/// The CSV's rows as numbers: the 61 columns after the timecode and count.
fn csv_rows(csv: &str) -> (Vec<String>, Vec<Vec<f32>>) {
    let mut lines = csv.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').skip(2).map(|x| x.parse().unwrap()).collect())
        .collect();
    (header[2..].to_vec(), rows)
}

fn listen() -> (UdpSocket, String) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = s.local_addr().unwrap().to_string();
    (s, addr)
}

fn receive(s: &UdpSocket, n: usize) -> Vec<Received> {
    let mut buf = [0u8; 2048];
    (0..n)
        .map(|_| {
            let len = s.recv(&mut buf).expect("a frame within 5 s");
            decode(&buf[..len], Instant::now())
        })
        .collect()
}

/// 60 s at 60 fps: every frame arrives, in order, stamped at the audio's clock, with the
/// values of the Live Link CSV of the same weights; the arrival jitter is measured.
#[test]
fn a_minute_at_60_fps_arrives_whole_in_order_on_the_audio_clock() {
    let (socket, addr) = listen();
    let target = Target::new(&addr, "MetaHuman_A", "vqface-test", 60).unwrap();
    let s = solved(60.0).resampled(60.0);
    assert_eq!(s.frames, 3600);
    let (header, rows) = csv_rows(&s.live_link_csv());
    assert_eq!(
        &header[..52],
        &ARKIT_52.map(String::from)[..],
        "ARKit order"
    );
    let sender = std::thread::spawn(move || livelink::stream(&s, &target).unwrap());
    let got = receive(&socket, 3600);
    let sent = sender.join().unwrap();
    let first = sent.first;
    let t0 = got[0].at;
    let mut jitter: Vec<f64> = Vec::new();
    for (k, r) in got.iter().enumerate() {
        assert_eq!(
            r.frame,
            first.wrapping_add(k as u32),
            "frame {k} dropped or out of order"
        );
        assert_eq!((r.rate, r.subframe), ((60, 1), 0.0));
        assert_eq!(
            (r.device.as_str(), r.subject.as_str()),
            ("vqface-test", "MetaHuman_A")
        );
        assert_eq!(r.values, rows[k], "frame {k}: not the CSV's values");
        let due = k as f64 / 60.0;
        jitter.push(((r.at - t0).as_secs_f64() - due).abs() * 1e3);
    }
    let worst = (0..jitter.len())
        .max_by(|&a, &b| jitter[a].total_cmp(&jitter[b]))
        .unwrap();
    let late = jitter.iter().filter(|&&j| j > 2.0).count();
    jitter.sort_by(f64::total_cmp);
    let at = |q: f64| jitter[((jitter.len() as f64 * q) as usize).min(jitter.len() - 1)];
    let (p99, p999, max) = (at(0.99), at(0.999), jitter[jitter.len() - 1]);
    eprintln!(
        "Live Link 60 s at 60 fps on loopback: 3600 of 3600 frames in order; arrival jitter \
         p99 {p99:.3} ms, p99.9 {p999:.3} ms, max {max:.3} ms (frame {worst}); {late} frames over 2 ms; \
         sent late by p99 {:.3} ms, p99.9 {:.3} ms, max {:.3} ms",
        sent.late_ms(0.99),
        sent.late_ms(0.999),
        sent.max_late_ms()
    );
    assert_eq!(sent.frames, 3600);
    // The sender's lateness is part of what the listener sees (its clock starts at the first
    // packet's arrival, so a late first packet shifts every later one).
    assert!(
        sent.late_ms(0.5) <= at(0.5) + 1.0,
        "the sender's median lateness"
    );
    // The clock itself (the sender's sleep-then-spin) holds 2 ms; a frame or a few a
    // minute wait longer for the scheduler of a busy 2-core machine (measured up to 10 ms).
    assert!(
        p99 <= 2.0 && max <= 20.0,
        "jitter p99 {p99:.3} ms, max {max:.3} ms"
    );
}

/// 30 fps too, the rotations at rest, and bad targets refused by name.
#[test]
fn thirty_fps_rest_rotations_and_bad_targets() {
    let (socket, addr) = listen();
    let s = solved(1.0).resampled(30.0);
    assert_eq!(s.frames, 30);
    let target = Target::new(&addr, "vqface", "vqface", 30).unwrap();
    livelink::stream(&s, &target).unwrap();
    let got = receive(&socket, 30);
    assert!(
        got.iter()
            .all(|r| r.rate == (30, 1) && r.values[52..] == [0.0; 9])
    );
    for (addr, fps, subject, want) in [
        ("127.0.0.1:11111", 25, "s", "30 or 60"),
        ("no-port", 60, "s", "HOST:PORT"),
        ("127.0.0.1:11111", 60, "", "subject"),
    ] {
        let e = Target::new(addr, subject, "d", fps)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{e}");
    }
    let mut plain = solved(1.0);
    plain.names = (0..52).map(|i| format!("shape{i}")).collect();
    let e = plain.live_link_values().unwrap_err().to_string();
    assert!(e.contains("ARKit"), "{e}");
}

/// Resampling keeps the length in seconds and interpolates linearly between frames.
#[test]
fn resampling_interpolates_in_time() {
    let s = Solved {
        names: vec!["JawOpen".into()],
        fps: 25.0,
        frames: 3,
        weights: vec![vec![0.0], vec![1.0], vec![0.5]],
        rms_error: 0.0,
        max_frame_error: 0.0,
    };
    let r = s.resampled(50.0);
    assert_eq!(r.frames, 6);
    let w: Vec<f32> = r.weights.iter().map(|w| w[0]).collect();
    assert_eq!(w, vec![0.0, 0.5, 1.0, 0.75, 0.5, 0.5]);
}
