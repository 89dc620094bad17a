// quadswarm view: the swarm drawn on canvas from frames (gcs/view/frames.py says what a frame holds).
// Live: frames arrive over server-sent events (/events); replay: all of them at once (/frames.json)
// and a slider picks the instant. No library, no build step. Positions are swarm NED metres.
"use strict";
(() => {
  const HISTORY_S = 60;        // sim s of plots kept live
  const TRAIL_S = 10;          // sim s of trail behind each vehicle
  const MAX_FRAMES = 1500;     // live frames kept at most
  const LABELS_UP_TO = 40;     // sysid labels on the views up to this many vehicles
  const MODE_COLOURS = {GUIDED: "#2a9d8f", AUTO: "#457b9d", LOITER: "#6c757d", RTL: "#f4a261", LAND: "#e9c46a",
                        BRAKE: "#e76f51"};
  const S = {meta: null, frames: [], received: 0, cur: -1, ended: false, bounds: null, pending: false, rows: new Map()};
  const $ = (id) => document.getElementById(id);

  function prep(f) {
    f.row = new Map(f.ids.map((s, i) => [s, i]));
    f.frow = new Map(f.fol.map((s, i) => [s, i]));
    f.drow = new Map(f.dk.map((k, i) => [k, i]));
    return f;
  }
  const frame = () => S.frames[S.cur];
  const modeName = (m) => (m === null || m === undefined) ? "-" : (S.meta.modes[m] || `mode ${m}`);

  // ---- what the tests (and a curious user's console) can read -------------------------------------
  window.qsView = {
    state: () => ({kind: S.meta && S.meta.kind, ended: S.ended, frames: S.frames.length, received: S.received, cur: S.cur}),
    frame: () => frame() || null,
    vehicles: () => (frame() ? frame().ids.slice() : []),
    link: (sysid) => { const f = frame(); const i = f && f.row.get(sysid); return i === undefined ? null : (f.alive[i] ? "ok" : "lost"); },
    // the points a plot draws: [[t, value], ...] for "R" / "err" (key: sysid) or "d" (key: "a-b", sysid, "min")
    series: (kind, key) => seriesOf(kind, key, plotFrames()).map(([t, v]) => [t, v]),
    seek: (k) => { S.cur = Math.max(0, Math.min(S.frames.length - 1, k)); $("slider").value = S.cur; draw(); },
  };

  // ---- data in ----------------------------------------------------------------------------------
  fetch("/meta.json").then((r) => r.json()).then((m) => {
    S.meta = m;
    $("kind").textContent = m.kind === "live" ? "live" : `replay of ${m.source}`;
    if (m.kind === "live") live(); else replay();
  });

  function live() {
    const es = new EventSource("/events");
    es.onopen = () => status("live");
    es.onmessage = (e) => {
      S.frames.push(prep(JSON.parse(e.data)));
      S.received++;
      const t0 = S.frames[S.frames.length - 1].t - HISTORY_S;
      let drop = 0;
      while (drop < S.frames.length - 1 && (S.frames[drop].t < t0 || S.frames.length - drop > MAX_FRAMES)) drop++;
      if (drop) S.frames.splice(0, drop);
      S.cur = S.frames.length - 1;
      grow(S.frames[S.cur]);
      schedule();
    };
    es.addEventListener("end", () => { S.ended = true; es.close(); status("run ended"); });
    es.onerror = () => { if (!S.ended) status("reconnecting"); };
  }

  function replay() {
    fetch("/frames.json").then((r) => r.json()).then((frames) => {
      S.frames = frames.map(prep);
      S.frames.forEach(grow);
      S.cur = 0;
      const sl = $("slider");
      sl.max = S.frames.length - 1;
      sl.oninput = () => { S.cur = +sl.value; schedule(); };
      $("replay").hidden = false;
      let playing = false, last = 0, at = 0;      // at: the playhead, sim s
      const step = (now) => {
        if (!playing) return;
        at += (now - last) / 1000 * +$("speed").value;
        last = now;
        let k = S.cur;
        while (k < S.frames.length - 1 && S.frames[k + 1].t <= at) k++;
        if (k !== S.cur) { S.cur = k; sl.value = k; draw(); }
        if (k >= S.frames.length - 1) { playing = false; $("play").textContent = "play"; } else requestAnimationFrame(step);
      };
      $("play").onclick = () => {
        playing = !playing;
        $("play").textContent = playing ? "pause" : "play";
        if (!playing) return;
        if (S.cur >= S.frames.length - 1) S.cur = 0;
        at = frame().t; last = performance.now();
        requestAnimationFrame(step);
      };
      status(`${S.frames.length} frames`);
      draw();
    });
  }

  function status(text) { $("status").textContent = text; }
  function schedule() {
    if (!S.pending) { S.pending = true; requestAnimationFrame(() => { S.pending = false; draw(); }); }
  }
  $("colorby").onchange = schedule;

  // the views' extent: every position, target and waypoint seen (it only grows, so nothing jumps)
  function grow(f) {
    const b = S.bounds || (S.bounds = {n0: Infinity, n1: -Infinity, e0: Infinity, e1: -Infinity, a0: 0, a1: -Infinity});
    for (const arr of [f.pos, f.tgt, f.path ? f.path : []]) {
      for (let i = 0; i + 2 < arr.length; i += 3) {
        if (arr[i] === null) continue;
        b.n0 = Math.min(b.n0, arr[i]); b.n1 = Math.max(b.n1, arr[i]);
        b.e0 = Math.min(b.e0, arr[i + 1]); b.e1 = Math.max(b.e1, arr[i + 1]);
        b.a0 = Math.min(b.a0, -arr[i + 2]); b.a1 = Math.max(b.a1, -arr[i + 2]);
      }
    }
  }

  // ---- drawing ----------------------------------------------------------------------------------
  function draw() {
    const f = frame();
    if (!f) return;
    const n = f.ids.length, lost = f.alive.filter((a) => !a).length;
    $("t").textContent = f.t === null ? "-" : f.t.toFixed(2);
    $("count").textContent = n;
    $("lost").textContent = lost;
    $("sep").textContent = f.sep === null ? "-" : `${f.sep.toFixed(3)} m` + (f.sep_pair.length ? ` (${f.sep_pair.join("-")})` : "");
    const trail = trailFrames(f);
    view($("top"), f, trail, (p) => [p[1], p[0]], ["east, m", "north, m"], true);
    view($("side"), f, trail, (p) => [p[1], -p[2]], ["east, m", "altitude, m"], false);
    const pf = plotFrames();
    $("dcap").innerHTML = f.dk.length && !f.dk[0].includes("-")
      ? (f.dk[0] === "min" ? "d<sub>min</sub>: the closest followers, m" : "d<sub>ij</sub>: each follower to its nearest follower, m")
      : "d<sub>ij</sub>: between followers, m";
    plot($("plotR"), "R", keysOf(pf, "fol"), pf, f);
    plot($("plotD"), "d", keysOf(pf, "dk"), pf, f);
    plot($("plotE"), "err", keysOf(pf, "fol"), pf, f);
    table(f);
  }

  function trailFrames(f) {
    const out = [];
    for (let k = S.cur; k >= 0 && S.frames[k].t >= f.t - TRAIL_S; k--) out.push(S.frames[k]);
    return out.reverse();
  }

  function colour(f, i) {
    const by = $("colorby").value;
    if (by === "mode") return MODE_COLOURS[modeName(f.mode[i])] || "#555";
    if (by === "battery") {
      const b = f.batt[i];
      return b < 0 ? "#999" : `hsl(${Math.round(1.2 * Math.max(0, Math.min(100, b)))}, 75%, 40%)`;
    }
    return f.alive[i] ? "#2a9d8f" : "#d62828";
  }

  function view(cv, f, trail, xy, axes, top) {
    const g = cv.getContext("2d"), W = cv.width, H = cv.height, pad = 34;
    g.clearRect(0, 0, W, H);
    const b = S.bounds;
    let x0 = b.e0, x1 = b.e1, y0 = top ? b.n0 : b.a0, y1 = top ? b.n1 : b.a1;
    if (!isFinite(x0)) return;
    const span = Math.max(x1 - x0, y1 - y0, 2) * 1.1, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    const k = Math.min((W - 2 * pad) / span, (H - 2 * pad) / (top ? span : Math.max(y1 - y0 + 1, 1) * 1.1));
    const X = (x) => W / 2 + (x - cx) * k, Y = (y) => H / 2 - (y - cy) * k;
    axesGrid(g, W, H, pad, X, Y, k, axes);
    const P = (arr, i) => (arr[3 * i] === null ? null : xy([arr[3 * i], arr[3 * i + 1], arr[3 * i + 2]]));
    if (f.path) {
      g.setLineDash([6, 4]); g.strokeStyle = "#7b8794"; g.lineWidth = 1.2; g.beginPath();
      for (let i = 0; i * 3 < f.path.length; i++) { const p = P(f.path, i); i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1])); }
      g.stroke(); g.setLineDash([]);
    }
    f.ids.forEach((s, i) => {          // trails: the leader's thicker (it is the formation's path flown)
      g.strokeStyle = s === f.leader ? "rgba(38,50,56,0.8)" : "rgba(69,123,157,0.35)";
      g.lineWidth = s === f.leader ? 2 : 1;
      g.beginPath();
      let on = false;
      for (const fr of trail) {
        const j = fr.row.get(s), p = j === undefined ? null : P(fr.pos, j);
        if (!p) { on = false; continue; }
        on ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]));
        on = true;
      }
      g.stroke();
    });
    const r = Math.max(2.5, Math.min(7, k * 0.15));
    f.ids.forEach((s, i) => {          // targets, and the line to each
      const p = P(f.pos, i), q = P(f.tgt, i);
      if (!q) return;
      g.strokeStyle = "#9c6644"; g.lineWidth = 1;
      g.strokeRect(X(q[0]) - r, Y(q[1]) - r, 2 * r, 2 * r);
      if (p) { g.beginPath(); g.moveTo(X(p[0]), Y(p[1])); g.lineTo(X(q[0]), Y(q[1])); g.stroke(); }
    });
    if (f.sep_pair.length === 2) {     // the closest pair
      const a = f.row.get(f.sep_pair[0]), c = f.row.get(f.sep_pair[1]);
      const p = a === undefined ? null : P(f.pos, a), q = c === undefined ? null : P(f.pos, c);
      if (p && q) { g.strokeStyle = "#d62828"; g.setLineDash([2, 2]); g.beginPath(); g.moveTo(X(p[0]), Y(p[1])); g.lineTo(X(q[0]), Y(q[1])); g.stroke(); g.setLineDash([]); }
    }
    g.font = "11px system-ui"; g.textBaseline = "bottom";
    f.ids.forEach((s, i) => {
      const p = P(f.pos, i);
      if (!p) return;
      const x = X(p[0]), y = Y(p[1]);
      g.fillStyle = colour(f, i);
      g.beginPath(); g.arc(x, y, s === f.leader ? r * 1.4 : r, 0, 2 * Math.PI); g.fill();
      if (!f.alive[i]) {               // lost: a cross over it, whatever the colouring
        g.strokeStyle = "#d62828"; g.lineWidth = 2; g.beginPath();
        g.moveTo(x - 2 * r, y - 2 * r); g.lineTo(x + 2 * r, y + 2 * r); g.moveTo(x + 2 * r, y - 2 * r); g.lineTo(x - 2 * r, y + 2 * r);
        g.stroke();
      }
      if (f.ids.length <= LABELS_UP_TO || !f.alive[i]) {
        g.fillStyle = "#222"; g.fillText(f.alive[i] ? String(s) : `${s} lost`, x + r + 2, y - r);
      }
    });
  }

  function axesGrid(g, W, H, pad, X, Y, k, axes) {
    const step = [0.5, 1, 2, 5, 10, 20, 50, 100].find((s) => s * k >= 40) || 200;
    g.strokeStyle = "#eee"; g.fillStyle = "#888"; g.lineWidth = 1; g.font = "10px system-ui";
    const lo = (px, inv) => Math.ceil(inv(px) / step) * step;
    for (let x = lo(0, (px) => (px - X(0)) / k); X(x) < W; x += step) {
      g.beginPath(); g.moveTo(X(x), 0); g.lineTo(X(x), H); g.stroke(); g.fillText(+x.toFixed(1), X(x) + 2, H - 4);
    }
    for (let y = Math.floor((Y(0) - H) / k / step) * step; Y(y) > 0; y += step) {
      g.beginPath(); g.moveTo(0, Y(y)); g.lineTo(W, Y(y)); g.stroke(); g.fillText(+y.toFixed(1), 2, Y(y) - 2);
    }
    g.fillStyle = "#555"; g.fillText(axes[0], W - 50, H - 14); g.fillText(axes[1], 4, 12);
  }

  // ---- plots ------------------------------------------------------------------------------------
  const plotFrames = () => S.frames;
  function keysOf(frames, field) {
    const seen = new Set();
    for (const f of frames) for (const k of f[field]) seen.add(k);
    return [...seen];
  }
  function seriesOf(kind, key, frames) {
    // a replay's frames never change: each series is gathered once
    const memo = S.meta && S.meta.kind === "replay" ? (S.memo || (S.memo = new Map())) : null;
    const id = `${kind}/${key}`;
    if (memo && memo.has(id)) return memo.get(id);
    const out = [];
    let last = null;
    for (const f of frames) {
      if (f.mt === null || f.mt === last) continue;    // one point per record tick
      const i = kind === "d" ? f.drow.get(String(key)) : f.frow.get(key);
      const arr = kind === "d" ? f.dv : f[kind];
      if (i !== undefined && arr[i] !== null) { out.push([f.mt, arr[i]]); last = f.mt; }
    }
    if (memo) memo.set(id, out);
    return out;
  }
  const hue = (key) => `hsl(${Math.round((parseInt(String(key).replace(/\D/g, "") || "0", 10) * 137.508) % 360)}, 65%, 42%)`;

  function plot(cv, kind, keys, frames, f) {
    const g = cv.getContext("2d"), W = cv.width, H = cv.height, L = 44, B = 18, T = 6, R = 8;
    g.clearRect(0, 0, W, H);
    const all = keys.map((k) => [k, seriesOf(kind, k, frames)]).filter(([, s]) => s.length);
    let t0 = Infinity, t1 = -Infinity, v0 = Infinity, v1 = -Infinity;
    for (const [, s] of all) for (const [t, v] of s) { t0 = Math.min(t0, t); t1 = Math.max(t1, t); v0 = Math.min(v0, v); v1 = Math.max(v1, v); }
    g.strokeStyle = "#ccc"; g.strokeRect(L, T, W - L - R, H - T - B);
    if (!all.length) { g.fillStyle = "#999"; g.fillText("no data yet", L + 8, T + 16); return; }
    if (t1 - t0 < 1e-6) t1 = t0 + 1;
    if (v1 - v0 < 1e-3) { v0 -= 0.005; v1 += 0.005; }
    const m = (v1 - v0) * 0.05; v0 -= m; v1 += m;
    const X = (t) => L + (t - t0) / (t1 - t0) * (W - L - R), Y = (v) => H - B - (v - v0) / (v1 - v0) * (H - T - B);
    g.fillStyle = "#666"; g.font = "10px system-ui";
    g.fillText(v1.toFixed(3), 2, T + 10); g.fillText(v0.toFixed(3), 2, H - B);
    g.fillText(`${t0.toFixed(1)} s`, L, H - 4); g.fillText(`${t1.toFixed(1)} s`, W - R - 44, H - 4);
    const every = Math.max(1, Math.floor(all[0][1].length / (W - L - R)));   // about one point a pixel
    for (const [k, s] of all) {
      g.strokeStyle = hue(k); g.lineWidth = 1; g.beginPath();
      g.moveTo(X(s[0][0]), Y(s[0][1]));
      for (let i = every; i < s.length; i += every) g.lineTo(X(s[i][0]), Y(s[i][1]));
      g.lineTo(X(s[s.length - 1][0]), Y(s[s.length - 1][1]));
      g.stroke();
    }
    if (S.meta.kind === "replay" && f.mt !== null) {   // the slider's instant
      g.strokeStyle = "#d62828"; g.beginPath(); g.moveTo(X(f.mt), T); g.lineTo(X(f.mt), H - B); g.stroke();
    }
    if (all.length <= 12) {
      all.forEach(([k], j) => { g.fillStyle = hue(k); g.fillText(String(k), W - R - 40, T + 12 + 11 * j); });
    }
  }

  // ---- the table --------------------------------------------------------------------------------
  function table(f) {
    const body = document.querySelector("#vehicles tbody");
    f.ids.forEach((s, i) => {
      let row = S.rows.get(s);
      if (!row) {
        const tr = document.createElement("tr");
        tr.dataset.sysid = s;
        tr.innerHTML = "<td></td><td></td><td></td><td></td><td class='link'></td><td></td><td></td>";
        const after = [...S.rows.keys()].filter((k) => k > s).sort((a, b) => a - b)[0];
        body.insertBefore(tr, after === undefined ? null : S.rows.get(after).tr);
        row = {tr, cells: [...tr.children], text: []};
        S.rows.set(s, row);
      }
      const j = f.frow.get(s);
      const arm = f.armed[i] === null ? "-" : (f.armed[i] ? "armed" : "disarmed");
      const err = j === undefined || f.err[j] === null ? "" : f.err[j].toFixed(3);
      const text = [String(s), s === f.leader ? "leader" : (j !== undefined ? "follower" : "-"), modeName(f.mode[i]), arm,
                    f.alive[i] ? "ok" : "lost", f.batt[i] < 0 ? "-" : `${f.batt[i]} %`, err];
      text.forEach((x, c) => { if (row.text[c] !== x) { row.cells[c].textContent = x; row.text[c] = x; } });
      row.tr.classList.toggle("lost", !f.alive[i]);
      row.tr.hidden = false;
    });
    for (const [s, row] of S.rows) if (!f.row.has(s)) row.tr.hidden = true;   // not in this frame (replay)
  }
})();
