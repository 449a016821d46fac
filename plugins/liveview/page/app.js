// WatchPose live view: the page the device serves (no library, no CDN).
// Frames arrive as binary WebSocket messages "WPF1" | u32 header length | JSON | JPEG and
// are acked once drawn (the server sends the next one only then: no queue builds up).
"use strict";

const $ = (id) => document.getElementById(id);
const MOTION = new Set(["motion_speed", "motion_accel", "motion_blur"]);
const WARN_TEXT = {
  blur: "Image blurred: hold the camera still",
  motion_speed: "Moving too fast: slow down",
  motion_accel: "Moving too fast: slow down",
  motion_blur: "Motion blur: slow down",
};
const RED_ALERTS = new Set(["too_fast", "too-fast-rotation", "too-fast-motion", "disk_low"]);

// what the benchmark and the tests read: one entry per frame drawn
const live = (window.__liveview = { stats: [], hello: null, session: null, acks: [], frames: 0 });

let ws = null;
let nextId = 1;
let lastState = {};
let balls = null; // the balls' picture (message "balls")
let warnUntil = 0;
let warnText = "";
let warnRed = true;
let shownTimes = [];
let drawing = Promise.resolve();

const query = new URLSearchParams(location.search);
if (query.has("token")) {
  // the server set a cookie with the token: keep it out of the address bar and history
  history.replaceState(null, "", location.pathname);
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss://" : "ws://";
  ws = new WebSocket(scheme + location.host + "/ws");
  ws.binaryType = "arraybuffer";
  setConn("connecting…", "");
  ws.onopen = () => setConn("live", "on");
  ws.onclose = () => {
    setConn("disconnected", "off");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onText(JSON.parse(ev.data));
    else {
      const recv = performance.timeOrigin + performance.now();
      drawing = drawing.then(() => onFrame(ev.data, recv)).catch((e) => console.error(e));
    }
  };
}

function setConn(text, cls) {
  const el = $("conn");
  el.textContent = text;
  el.className = "pill " + cls;
}

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
}

function command(name, args) {
  const id = nextId++;
  send({ type: "command", name, args: args || {}, id });
  showAck(`${name}…`, true);
  return id;
}

function showAck(text, ok) {
  const el = $("ack");
  el.textContent = text;
  el.className = ok ? "ack" : "ack bad";
}

// -- frames ------------------------------------------------------------------------------

async function onFrame(buf, recv) {
  const dv = new DataView(buf);
  if (dv.getUint32(0) !== 0x57504631) return; // "WPF1"
  const n = dv.getUint32(4);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, n)));
  const blob = new Blob([new Uint8Array(buf, 8 + n)], { type: "image/jpeg" });
  const bmp = await createImageBitmap(blob);
  const canvas = $("frame");
  if (canvas.width !== bmp.width || canvas.height !== bmp.height) {
    canvas.width = bmp.width;
    canvas.height = bmp.height;
  }
  canvas.getContext("2d").drawImage(bmp, 0, 0);
  bmp.close();
  send({ type: "ack", seq: header.seq });
  const drawn = performance.timeOrigin + performance.now();
  requestAnimationFrame(() => {
    const shown = performance.timeOrigin + performance.now();
    live.stats.push({ seq: header.seq, index: header.index, t_ns: header.t_ns,
      received_unix_ns: header.received_unix_ns, encoded_unix_ns: header.encoded_unix_ns,
      recv_ms: recv, drawn_ms: drawn, shown_ms: shown });
    if (live.stats.length > 5000) live.stats.splice(0, 1000);
  });
  live.frames++;
  shownTimes.push(drawn);
  while (shownTimes.length && drawn - shownTimes[0] > 2000) shownTimes.shift();
  update(header);
}

function fmt(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v !== "number") return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 0.01 || a >= 1e5)) return v.toExponential(2);
  return a >= 100 ? v.toFixed(0) : v.toPrecision(3);
}

function update(h) {
  const s = h.state || {};
  lastState = s;
  const rejected = s.rejected || {};
  const nRejected = Object.values(rejected).reduce((a, b) => a + b, 0);
  $("frames").textContent = s.frames !== undefined ? s.frames : h.index + 1;
  $("kept").textContent = s.kept !== undefined ? s.kept : "–";
  $("rejected").textContent = s.kept !== undefined ? nRejected : "–";
  const fps = shownTimes.length > 1 ? (shownTimes.length - 1) / ((shownTimes.at(-1) - shownTimes[0]) / 1000) : 0;
  $("fps").textContent = `${fps.toFixed(1)} fps`;
  // decision badge
  const badge = $("decision");
  badge.textContent = h.kept ? "KEPT" : s.paused ? "paused" : h.rejected || (h.tracked ? "" : "no marker");
  badge.className = h.kept ? "badge kept" : "badge";
  // motion and blur warnings: prominent while they last
  if (h.rejected && WARN_TEXT[h.rejected]) warn(WARN_TEXT[h.rejected], true, 1200);
  renderWarning();
  // coverage per shell
  const shells = s.shells || [];
  const cur = shells.find((x) => x.radius_m === s.shell_m);
  const cov = $("coverage");
  cov.textContent = cur ? `${(100 * cur.coverage).toFixed(0)} %` : "–";
  cov.dataset.value = cur ? cur.coverage : 0;
  renderShells(shells, s.shell_m);
  renderReasons(rejected);
  renderMetrics(h.metrics || {});
  $("pause").classList.toggle("active", !!s.paused);
  if (s.rho !== undefined && document.activeElement !== $("rho") && !$("rho").value) $("rho").value = s.rho;
  if (cur && document.activeElement !== $("lambda") && !$("lambda").value) $("lambda").value = cur.lambda;
  drawBalls(s);
}

function warn(text, red, ms) {
  warnText = text;
  warnRed = red;
  warnUntil = performance.now() + ms;
  renderWarning();
}

function renderWarning() {
  const el = $("warning");
  const on = performance.now() < warnUntil;
  el.classList.toggle("hidden", !on);
  el.classList.toggle("amber", on && !warnRed);
  if (on) el.textContent = warnText;
}
setInterval(renderWarning, 250);

function renderShells(shells, current) {
  const box = $("shells");
  if (box.childElementCount !== shells.length) {
    box.replaceChildren();
    for (const sh of shells) {
      const row = document.createElement("div");
      row.className = "shell";
      row.dataset.shell = sh.radius_m;
      const name = document.createElement("span");
      name.textContent = `${sh.radius_m} m`;
      const bar = document.createElement("div");
      bar.className = "bar";
      bar.append(document.createElement("i"));
      const txt = document.createElement("span");
      txt.className = "cov";
      const reset = document.createElement("button");
      reset.type = "button";
      reset.textContent = "reset";
      reset.className = "reset";
      confirmTap(reset, () => command("reset_shell", { shell_m: sh.radius_m }));
      row.append(name, bar, txt, reset);
      box.append(row);
    }
  }
  shells.forEach((sh, i) => {
    const row = box.children[i];
    row.classList.toggle("current", sh.radius_m === current);
    row.dataset.coverage = sh.coverage;
    row.querySelector(".bar > i").style.width = `${(100 * sh.coverage).toFixed(1)}%`;
    row.querySelector(".cov").textContent = `${(100 * sh.coverage).toFixed(0)} % · ${sh.kept}`;
  });
}

function renderReasons(rejected) {
  const items = Object.entries(rejected).sort((a, b) => b[1] - a[1]).slice(0, 6);
  const ul = $("reasons");
  ul.replaceChildren(...items.map(([k, v]) => {
    const li = document.createElement("li");
    li.textContent = `${k}: ${v}`;
    return li;
  }));
}

function renderMetrics(m) {
  const t = $("metrics");
  t.replaceChildren(...Object.keys(m).sort().map((k) => {
    const tr = document.createElement("tr");
    tr.dataset.key = k;
    const a = document.createElement("td");
    a.textContent = k;
    const b = document.createElement("td");
    b.textContent = fmt(m[k]);
    tr.append(a, b);
    return tr;
  }));
}

// -- the balls: azimuthal equal-area view down the reachable region's axis ---------------

let ballsDrawnAt = 0;

function basis(axis) {
  const a = axis || [0, 0, 1];
  const helper = Math.abs(a[2]) < 0.9 ? [0, 0, 1] : [1, 0, 0];
  const cross = (u, v) => [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
  const norm = (u) => { const n = Math.hypot(...u); return u.map((x) => x / n); };
  const e1 = norm(cross(helper, a));
  const e2 = cross(a, e1);
  return [a, e1, e2];
}

function project(v, b, size, rmax) {
  const [a, e1, e2] = b;
  const d = v[0] * a[0] + v[1] * a[1] + v[2] * a[2];
  const x = v[0] * e1[0] + v[1] * e1[1] + v[2] * e1[2];
  const y = v[0] * e2[0] + v[1] * e2[1] + v[2] * e2[2];
  const r = Math.sqrt(Math.max(0, 2 * (1 - d))); // equal-area radius = chord to the axis
  const n = Math.hypot(x, y) || 1;
  const k = (0.46 * size * r) / (n * rmax);
  return [size / 2 + k * x, size / 2 - k * y];
}

function drawBalls(s) {
  const now = performance.now();
  if (!balls || now - ballsDrawnAt < 200) return;
  ballsDrawnAt = now;
  const box = $("balls");
  const b = basis(balls.axis);
  balls.shells.forEach((sh, i) => {
    let fig = box.children[i];
    if (!fig) {
      fig = document.createElement("figure");
      const c = document.createElement("canvas");
      c.width = c.height = 300;
      const cap = document.createElement("figcaption");
      fig.append(c, cap);
      box.append(fig);
    }
    const c = fig.querySelector("canvas");
    const g = c.getContext("2d");
    const size = c.width;
    const t = sh.targets;
    let rmax = 0;
    for (let j = 0; j < t.length; j += 3) {
      const d = (t[j] * b[0][0] + t[j + 1] * b[0][1] + t[j + 2] * b[0][2]) / 1000;
      rmax = Math.max(rmax, Math.sqrt(Math.max(0, 2 * (1 - d))));
    }
    rmax = rmax || 1;
    g.fillStyle = "#000";
    g.fillRect(0, 0, size, size);
    g.strokeStyle = "#555";
    g.beginPath();
    g.arc(size / 2, size / 2, 0.46 * size, 0, 2 * Math.PI);
    g.stroke();
    for (let j = 0; j < t.length; j += 3) {
      const [u, w] = project([t[j] / 1000, t[j + 1] / 1000, t[j + 2] / 1000], b, size, rmax);
      g.fillStyle = sh.covered[j / 3] === "1" ? "#d0584a" : "#5a5a5a";
      g.fillRect(u - 1.5, w - 1.5, 3, 3);
    }
    g.fillStyle = "#ff3b30";
    for (let j = 0; j < sh.kept.length; j += 3) {
      const [u, w] = project([sh.kept[j] / 1000, sh.kept[j + 1] / 1000, sh.kept[j + 2] / 1000], b, size, rmax);
      g.beginPath();
      g.arc(u, w, 4, 0, 2 * Math.PI);
      g.fill();
    }
    if (s.shell_m === sh.radius_m && s.viewpoint) {
      const [u, w] = project(s.viewpoint, b, size, rmax);
      if (s.hint) {
        const [hu, hv] = project(s.hint, b, size, rmax);
        g.strokeStyle = "#ffd60a";
        g.lineWidth = 3;
        g.beginPath();
        g.moveTo(u, w);
        g.lineTo(hu, hv);
        g.stroke();
        g.beginPath();
        g.arc(hu, hv, 8, 0, 2 * Math.PI);
        g.stroke();
      }
      g.strokeStyle = "#34c759";
      g.lineWidth = 4;
      g.beginPath();
      g.arc(u, w, 11, 0, 2 * Math.PI);
      g.stroke();
      g.lineWidth = 1;
    }
    const info = (lastState.shells || []).find((x) => x.radius_m === sh.radius_m);
    fig.querySelector("figcaption").textContent =
      `${sh.radius_m} m · ${info ? (100 * info.coverage).toFixed(0) : "?"} % · ${sh.kept.length / 3} kept`;
  });
}

// -- text messages -----------------------------------------------------------------------

function onText(m) {
  switch (m.type) {
    case "hello":
      live.hello = m;
      $("controls").classList.toggle("hidden", !m.controls);
      renderLauncher(m.launcher);
      break;
    case "session":
      live.session = m;
      if (m.running) {
        $("session").textContent = `${m.camera}${m.tracker ? " + " + m.tracker : ""} · ${m.session_id}`;
        $("ended").classList.add("hidden");
        $("controls").querySelectorAll("button").forEach((b) => (b.disabled = !m.controls));
      } else {
        $("session").textContent = "no session";
      }
      break;
    case "balls":
      balls = m;
      ballsDrawnAt = 0;
      drawBalls(lastState);
      break;
    case "alert":
      warn(m.message, RED_ALERTS.has(m.code), 3000);
      break;
    case "sample":
      break;
    case "ack":
      live.acks.push(m);
      showAck(`${m.name}: ${m.message}`, m.ok);
      break;
    case "ended": {
      const s = m.summary || {};
      const el = $("ended");
      el.classList.remove("hidden");
      el.textContent = `session ended: ${s.end_reason} · ${s.processed} frames, kept ${s.accepted}`;
      break;
    }
    case "launcher":
      renderLauncher(m);
      break;
    case "error":
      showAck(m.message, false);
      break;
  }
}

function renderLauncher(l) {
  const box = $("launcher");
  box.classList.toggle("hidden", !l);
  if (!l) return;
  const modes = $("modes");
  modes.replaceChildren(...(l.modes || []).map((mode) => {
    const b = document.createElement("button");
    b.type = "button";
    b.dataset.mode = mode;
    b.textContent = `Start ${mode}`;
    b.disabled = !!l.running;
    b.addEventListener("click", () => send({ type: "start", mode, id: nextId++ }));
    return b;
  }));
  $("stop-run").disabled = !l.running;
  $("run-status").textContent = l.running ? `running: ${l.running}${l.out ? " → " + l.out : ""}` : (l.last || "idle");
}

// -- controls ----------------------------------------------------------------------------

function confirmTap(button, action) {
  // a second tap within 3 s confirms (no dialog: it works the same on a phone)
  let armed = -Infinity; // not 0: performance.now() starts at page load
  const label = button.textContent;
  button.addEventListener("click", () => {
    if (performance.now() - armed < 3000) {
      armed = -Infinity;
      button.textContent = label;
      action();
    } else {
      armed = performance.now();
      button.textContent = "tap again";
      setTimeout(() => (button.textContent = label), 3000);
    }
  });
}

$("pause").addEventListener("click", () => command("pause"));
$("resume").addEventListener("click", () => command("resume"));
confirmTap($("stop"), () => command("stop"));
$("set-lambda").addEventListener("click", () => command("set_lambda", { value: Number($("lambda").value) }));
$("set-rho").addEventListener("click", () => command("set_rho", { value: Number($("rho").value) }));
$("stop-run").addEventListener("click", () => send({ type: "stop_run", id: nextId++ }));

connect();
