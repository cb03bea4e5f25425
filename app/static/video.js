// Camera video over WebRTC: the offer goes to POST /api/video/offer with this page's token (the
// same HTTP, TLS and roles as every request), the picture plays in a <video>, and every shown
// frame's stamp (app/video/stamp.py: the capture time drawn into its top strip) is read off a
// canvas, so the video's age is glass to glass: capture on the server until shown here.
//
// Keep the stamp's layout in step with app/video/stamp.py.
const MARKERS = 2, DATA_BITS = 32, CHECK_BITS = 8, CELLS = MARKERS + DATA_BITS + CHECK_BITS;
const WRAP = 2 ** 32;

export const cellPx = (width) => Math.max(2, Math.floor(width / CELLS));

export function checkByte(ms) {
  const b = [(ms >>> 24) & 255, (ms >>> 16) & 255, (ms >>> 8) & 255, ms & 255];
  return ((b[0] + 3 * b[1] + 5 * b[2] + 7 * b[3]) & 255) ^ 0x5a;
}

// the stamp's milliseconds from RGBA pixels of the top strip (width x cell rows), or null
export function readStamp(rgba, width) {
  const c = cellPx(width), q = Math.max(1, Math.floor(c / 4));
  const means = [];
  for (let i = 0; i < CELLS; i++) {
    let sum = 0, n = 0;
    for (let y = q; y < c - q; y++) {
      for (let x = i * c + q; x < (i + 1) * c - q; x++) {
        const k = (y * width + x) * 4;
        sum += (rgba[k] + rgba[k + 1] + rgba[k + 2]) / 3; n++;
      }
    }
    means.push(n ? sum / n : 0);
  }
  const white = means[0], black = means[1];
  if (white - black < 48) return null;
  const cut = (white + black) / 2;
  let ms = 0, check = 0;
  for (let i = 0; i < DATA_BITS; i++) ms = ms * 2 + (means[MARKERS + i] > cut ? 1 : 0);
  for (let i = 0; i < CHECK_BITS; i++) check = check * 2 + (means[MARKERS + DATA_BITS + i] > cut ? 1 : 0);
  return check === checkByte(ms) ? ms : null;
}

// how long before serverMs (the server's monotonic clock, ms) a stamp was taken, across the wrap
export function ageMs(stamp, serverMs) {
  const d = (((Math.round(serverMs) % WRAP) - stamp) % WRAP + WRAP) % WRAP;
  return d < WRAP / 2 ? d : d - WRAP;
}

// One camera's stream into `video`. serverNow() gives the server's clock in ms (or null while
// the link has no clock offset yet). The figures are on the returned object (the tests read them).
export function watch({ video, camera, token, serverNow }) {
  const canvas = document.createElement("canvas");
  const ctx = canvas.getContext("2d", { willReadFrequently: true });
  const feed = {
    camera, state: "connecting", error: null, stamps: [], shown: [], lastNew: null,
    ages: [], log: [], pc: null, closed: false,
  };
  async function start() {
    const pc = new RTCPeerConnection();
    feed.pc = pc;
    const tr = pc.addTransceiver("video", { direction: "recvonly" });
    // no waiting for smoothness: a late picture is shown late or not at all, never held back
    if ("jitterBufferTarget" in tr.receiver) tr.receiver.jitterBufferTarget = 0;
    pc.ontrack = (ev) => { video.srcObject = ev.streams[0] || new MediaStream([ev.track]); };
    pc.onconnectionstatechange = () => {
      feed.state = pc.connectionState;
      if (["failed", "closed", "disconnected"].includes(pc.connectionState) && !feed.closed) retry();
    };
    await pc.setLocalDescription(await pc.createOffer());
    await new Promise((ok) => {  // the whole offer at once: no trickle over HTTP
      if (pc.iceGatheringState === "complete") return ok();
      pc.addEventListener("icegatheringstatechange", () => pc.iceGatheringState === "complete" && ok());
      setTimeout(ok, 300);  // or without the rest: the server learns them from the checks
    });
    const res = await fetch("/api/video/offer", {
      method: "POST",
      headers: { "Content-Type": "application/json", Authorization: `Bearer ${token}` },
      body: JSON.stringify({ camera, type: "offer", sdp: pc.localDescription.sdp }),
    });
    if (!res.ok) throw new Error(`${res.status}: ${(await res.json()).detail}`);
    await pc.setRemoteDescription(await res.json());
  }
  let retrying = null;
  function retry() {
    if (retrying || feed.closed) return;
    retrying = setTimeout(() => { retrying = null; feed.pc?.close(); go(); }, 2000);
  }
  function go() {
    start().catch((e) => { feed.state = "failed"; feed.error = String(e.message || e); retry(); });
  }
  function onFrame() {
    if (feed.closed) return;
    const w = video.videoWidth, h = video.videoHeight;
    if (w && h) {
      const c = cellPx(w);
      if (canvas.width !== w || canvas.height !== c) { canvas.width = w; canvas.height = c; }
      ctx.drawImage(video, 0, 0, w, c, 0, 0, w, c);
      const stamp = readStamp(ctx.getImageData(0, 0, w, c).data, w);
      const here = performance.now();
      if (stamp !== null && stamp !== feed.stamps.at(-1)) {
        feed.stamps.push(stamp); feed.lastNew = here; feed.shown.push(here);
        if (feed.stamps.length > 300) feed.stamps.shift();
        const now = serverNow();
        if (now !== null) {
          const age = ageMs(stamp, now);
          feed.ages.push([here, age]);
          feed.log.push([here, stamp, age]);  // for the bench (bench/bench_video.py)
          if (feed.log.length > 5000) feed.log.shift();
        }
      }
      while (feed.shown.length && here - feed.shown[0] > 1000) feed.shown.shift();
      while (feed.ages.length && here - feed.ages[0][0] > 1000) feed.ages.shift();
    }
    video.requestVideoFrameCallback(onFrame);
  }
  video.requestVideoFrameCallback(onFrame);
  feed.stats = () => {
    const a = feed.ages.map((x) => x[1]).sort((x, y) => x - y);
    return {
      age_p50_ms: a.length ? a[Math.floor(a.length / 2)] : null,
      age_max_ms: a.length ? a.at(-1) : null,
      fps: feed.shown.length,
      since_ms: feed.lastNew === null ? null : performance.now() - feed.lastNew,
    };
  };
  feed.close = () => { feed.closed = true; feed.pc?.close(); video.srcObject = null; };
  go();
  return feed;
}
