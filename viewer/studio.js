// vqface studio: upload or record speech, type the emotion sentence, generate through
// POST /v1/generate and watch the face in sync with its audio (the viewer), or stream the
// microphone through /v1/stream and watch the face as it speaks.
//
// URL parameters for unattended runs (the headless tests): ?audio=URL&text=…&generate=1
// fetches audio and generates; ?live=1&seconds=S streams S seconds of microphone audio live.
// The page's progress is in #studio-status as JSON (window.vqfaceStudio).

const $ = (id) => document.getElementById(id);
const studio = { info: null, generated: false, frames: 0, error: null, live: null };
const EXAMPLES = [
  'A woman feels happy.', 'A man feels furious.', 'She is sad.', 'He looks surprised.',
  'A person feels disgusted.', 'An impassive man.',
];
let audioBlob = null, lastGlb = null;

function report() {
  $('studio-status').textContent = JSON.stringify(studio);
  window.vqfaceStudio = studio;
}
function say(text, error = false) {
  $('message').textContent = text;
  $('message').className = error ? 'error' : '';
  if (error) studio.error = text;
  report();
}
function viewer() { return window.vqfaceViewerApi; }
async function whenViewer() {
  for (let i = 0; i < 200 && !viewer(); i++) await new Promise((r) => setTimeout(r, 20));
  return viewer();
}

function texts() {
  return $('text').value.split('\n').map((t) => t.trim()).filter((t) => t.length);
}

async function loadInfo() {
  const r = await fetch('/v1/info');
  studio.info = await r.json();
  const sel = $('subject');
  for (const s of studio.info.subjects || []) {
    const o = document.createElement('option');
    o.value = o.textContent = s;
    sel.appendChild(o);
  }
  for (const e of EXAMPLES) {
    const b = document.createElement('button');
    b.textContent = e.replace(/\.$/, '');
    b.addEventListener('click', () => { $('text').value = e; });
    $('examples').appendChild(b);
  }
  report();
}

function query(format) {
  const q = new URLSearchParams();
  for (const t of texts()) q.append('text', t);
  q.set('subject', $('subject').value);
  q.set('seed', $('seed').value.trim() || '0');
  q.set('format', format);
  return q.toString();
}

async function post(format) {
  const r = await fetch('/v1/generate?' + query(format), { method: 'POST', body: audioBlob });
  if (!r.ok) {
    let msg = `${r.status}`;
    try { msg = (await r.json()).error; } catch (e) { /* not JSON */ }
    throw new Error(msg);
  }
  return r;
}

async function generate() {
  if (!audioBlob) { say('Choose or record speech first.', true); return; }
  say('Generating…');
  const t0 = performance.now();
  try {
    const r = await post('glb');
    studio.frames = Number(r.headers.get('x-vqface-frames') || 0);
    const glb = await r.blob();
    if (lastGlb) URL.revokeObjectURL(lastGlb);
    lastGlb = URL.createObjectURL(glb);
    const a = $('dl-glb');
    a.href = lastGlb; a.download = 'face.glb'; a.hidden = false;
    $('dl-npy').hidden = false;
    const v = await whenViewer();
    v.load(lastGlb, URL.createObjectURL(audioBlob), true, () => {
      studio.generated = true;
      say(`${studio.frames} frames in ${((performance.now() - t0) / 1000).toFixed(1)} s`);
    });
  } catch (e) {
    say('Generation failed: ' + e.message, true);
  }
}

$('dl-npy').addEventListener('click', async (ev) => {
  ev.preventDefault();
  try {
    const blob = await (await post('npy')).blob();
    const a = document.createElement('a');
    a.href = URL.createObjectURL(blob); a.download = 'params.npy'; a.click();
  } catch (e) { say('Download failed: ' + e.message, true); }
});

$('audio-file').addEventListener('change', (e) => {
  const f = e.target.files[0];
  if (f) { audioBlob = f; say(`${f.name}: ready`); }
});
$('generate').addEventListener('click', generate);

// --- 16 kHz capture (recording and live mode share it) ---------------------------------
async function capture(onChunk) {
  const stream = await navigator.mediaDevices.getUserMedia({ audio: { channelCount: 1 } });
  const ctx = new AudioContext({ sampleRate: 16000 });
  const src = ctx.createMediaStreamSource(stream);
  const node = ctx.createScriptProcessor(1024, 1, 1);
  node.onaudioprocess = (e) => onChunk(e.inputBuffer.getChannelData(0));
  src.connect(node);
  node.connect(ctx.destination);
  return () => { node.disconnect(); src.disconnect(); stream.getTracks().forEach((t) => t.stop()); ctx.close(); };
}

function wav(chunks) {
  const n = chunks.reduce((a, c) => a + c.length, 0);
  const buf = new DataView(new ArrayBuffer(44 + 2 * n));
  const str = (o, s) => { for (let i = 0; i < s.length; i++) buf.setUint8(o + i, s.charCodeAt(i)); };
  str(0, 'RIFF'); buf.setUint32(4, 36 + 2 * n, true); str(8, 'WAVE'); str(12, 'fmt ');
  buf.setUint32(16, 16, true); buf.setUint16(20, 1, true); buf.setUint16(22, 1, true);
  buf.setUint32(24, 16000, true); buf.setUint32(28, 32000, true); buf.setUint16(32, 2, true);
  buf.setUint16(34, 16, true); str(36, 'data'); buf.setUint32(40, 2 * n, true);
  let o = 44;
  for (const c of chunks) for (const x of c) { buf.setInt16(o, Math.max(-1, Math.min(1, x)) * 32767, true); o += 2; }
  return new Blob([buf], { type: 'audio/wav' });
}

let stopRec = null;
$('record').addEventListener('click', async () => {
  if (stopRec) {
    stopRec(); stopRec = null;
    $('record').textContent = 'Record';
    return;
  }
  const chunks = [];
  try {
    const stop = await capture((c) => { chunks.push(Float32Array.from(c)); $('rec-info').textContent = `${(chunks.length * 1024 / 16000).toFixed(1)} s`; });
    stopRec = () => { stop(); audioBlob = wav(chunks); say('Recording ready: generate.'); };
    $('record').textContent = 'Stop';
  } catch (e) { say('No microphone: ' + e.message, true); }
});

// --- Live mode ---------------------------------------------------------------------------
let liveStop = null;
async function startLive(seconds) {
  const v = await whenViewer();
  await new Promise((res) => v.load('/v1/rig.glb', null, false, res));
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const ws = new WebSocket(`${proto}://${location.host}/v1/stream`);
  ws.binaryType = 'arraybuffer';
  const live = { phase: 'connecting', frames_received: 0, first_frame_s: null, last_frame_s: null, sent_s: 0, done: false, error: null, fps: null };
  studio.live = live;
  const queue = [];
  // `stopped`: set when the stream is ended; audio the capture still delivers after that is
  // neither sent nor counted (the server takes no audio after `end`, so counting it made
  // `sent_s` run ahead of the frames by a capture chunk, 64 ms, in the e2e test).
  let t0 = 0, playStart = null, stopCapture = null, stopped = false;
  ws.onopen = () => {
    ws.send(JSON.stringify({ text: texts().length > 1 ? texts() : texts()[0], subject: $('subject').value, sample_rate: 16000, rig: true }));
  };
  ws.onmessage = async (m) => {
    const msg = JSON.parse(m.data);
    if (msg.error) { live.error = msg.error; say('Live: ' + msg.error, true); return; }
    if (msg.start) {
      t0 = performance.now();
      live.phase = 'opening the microphone';
      report();
      stopCapture = await capture((c) => {
        live.phase = 'streaming';
        if (stopped || ws.readyState !== 1) return;
        const pcm = new Int16Array(c.length);
        for (let i = 0; i < c.length; i++) pcm[i] = Math.max(-1, Math.min(1, c[i])) * 32767;
        ws.send(pcm.buffer);
        live.sent_s += c.length / 16000;
        // An unattended run ends on the audio clock, after `seconds` of audio sent: a page
        // timer runs on Chromium's virtual time under --virtual-time-budget, which races
        // ahead of the real-time capture (it had ended e2e runs after 0–0.5 s of audio).
        if (seconds && live.sent_s >= seconds && liveStop) liveStop();
      });
      say('Live: speak…');
      return;
    }
    if (msg.frame !== undefined) {
      const t = (performance.now() - t0) / 1000;
      if (live.first_frame_s === null) live.first_frame_s = t;
      live.last_frame_s = t;
      live.frames_received++;
      queue.push(msg);
      // Frames arrive a hop at a time; play them back at 25 fps from the first one.
      if (playStart === null) playStart = performance.now();
    }
    if (msg.done) {
      live.done = true;
      live.server_frames = msg.frames;
      const span = live.last_frame_s - live.first_frame_s;
      live.fps = live.frames_received / Math.max(live.last_frame_s, 1e-3);
      live.span_s = span;
      say(`Live: ${live.frames_received} frames`);
    }
    report();
  };
  function animate() {
    if (playStart !== null && queue.length) {
      const due = Math.floor((performance.now() - playStart) / 40);
      let msg = null;
      while (queue.length && queue[0].frame <= due) msg = queue.shift();
      if (msg) v.applyRigFrame(msg.weights, msg.jaw, msg.frame);
    }
    if (!live.done || queue.length) requestAnimationFrame(animate);
  }
  requestAnimationFrame(animate);
  liveStop = () => {
    stopped = true;
    if (stopCapture) stopCapture();
    if (ws.readyState === 1) ws.send(JSON.stringify({ end: true }));
    liveStop = null;
    $('live').textContent = 'Live (microphone)';
  };
  $('live').textContent = 'Stop live';
}
$('live').addEventListener('click', () => (liveStop ? liveStop() : startLive(0)));

// --- Unattended runs -------------------------------------------------------------------------
(async () => {
  await loadInfo();
  const p = new URLSearchParams(location.search);
  if (p.get('text')) $('text').value = p.get('text');
  if (p.get('audio')) {
    audioBlob = await (await fetch(p.get('audio'))).blob();
  }
  if (p.get('generate') === '1') await generate();
  if (p.get('live') === '1') {
    await startLive(Number(p.get('seconds') || 4));
    // Under --virtual-time-budget (the e2e test) Chromium's virtual time races ahead while
    // the page only waits, and the fake microphone opens and plays in real time: it had the
    // DOM dumped while the microphone was still opening. Virtual time stands still while a
    // request is in flight, so one is kept in flight until the stream is done.
    while (studio.live && !studio.live.done && !studio.live.error) {
      await fetch('/v1/health', { cache: 'no-store' }).catch(() => {});
    }
  }
  report();
})().catch((e) => say(String(e), true));
