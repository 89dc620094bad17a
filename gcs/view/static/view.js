// quadswarm view: the swarm drawn on canvas from frames (gcs/view/frame_json.py says what a frame holds).
// Live: frames arrive over server-sent events (/events); replay: all of them at once (/frames.json)
// and a slider picks the instant. No library, no build step. Positions are swarm NED metres.
"use strict";
(() => {
  const HISTORY_S = 60;        // sim s of plots kept live
  const TRAIL_S = 10;          // sim s of trail behind each vehicle
  const TRAIL_SEGMENTS = 5000; // trail points of all vehicles together at most (60 for each of a few)
  const MAX_FRAMES = 1500;     // live frames kept at most
  const LABELS_UP_TO = 40;     // sysid labels on the views up to this many vehicles
  const MAX_LINES = 24;        // a plot draws every series up to this many, else their band
  const TABLE_MS = 250;        // the table is refreshed at most this often (wall ms): 250 rows cost a layout
  const KINDS = {R: ["fol", "R"], err: ["fol", "err"], d: ["dk", "dv"]};    // plot -> a frame's keys, values
  const MODE_COLOURS = {GUIDED: "#2a9d8f", AUTO: "#457b9d", LOITER: "#6c757d", RTL: "#f4a261", LAND: "#e9c46a",
                        BRAKE: "#e76f51"};
  const S = {meta: null, frames: [], received: 0, draws: 0, drawMs: 0, cur: -1, ended: false, bounds: null, pending: false, rows: new Map(), tableAt: -1e9, lastMt: null,
             plots: Object.fromEntries(Object.keys(KINDS).map((k) => [k, {series: new Map(), band: {t: [], lo: [], mid: [], hi: []}}]))};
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
    state: () => ({kind: S.meta && S.meta.kind, ended: S.ended, frames: S.frames.length, received: S.received, cur: S.cur,
                   draws: S.draws, drawMs: S.drawMs}),
    frame: () => frame() || null,
    vehicles: () => (frame() ? frame().ids.slice() : []),
    link: (sysid) => { const f = frame(); const i = f && f.row.get(sysid); return i === undefined ? null : (f.alive[i] ? "ok" : "lost"); },
    // the points a plot draws: [[t, value], ...] for "R" / "err" (key: sysid) or "d" (key: "a-b", sysid, "min")
    series: seriesOf,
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
    es.onopen = () => status(S.frames.length ? "live" : "connected, waiting for the formation to start");
    es.onmessage = (e) => {
      const f = prep(JSON.parse(e.data));
      S.frames.push(f);
      if (++S.received === 1) status("live");
      addPoints(f);
      const t0 = f.t - HISTORY_S;
      let drop = 0;
      while (drop < S.frames.length - 1 && (S.frames[drop].t < t0 || S.frames.length - drop > MAX_FRAMES)) drop++;
      if (drop) S.frames.splice(0, drop);
      if (S.received % 50 === 0) trimPoints(t0);
      S.cur = S.frames.length - 1;
      grow(S.frames[S.cur]);
      schedule();
    };
    es.addEventListener("end", () => { S.ended = true; es.close(); status("run ended"); schedule(); });
    es.onerror = () => { if (!S.ended) status("reconnecting"); };
  }

  function replay() {
    fetch("/frames.json").then((r) => r.json()).then((frames) => {
      S.frames = frames.map(prep);
      S.frames.forEach((f) => { grow(f); addPoints(f); });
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

  function text(id, value) { const el = $(id); if (el.textContent !== value) el.textContent = value; }
  const status = (value) => text("status", value);
  // one draw for the frames that arrived meanwhile: a task after them, not an animation frame (a
  // background or headless page gets few of those), so every frame is drawn unless a draw is late
  function schedule() {
    if (!S.pending) { S.pending = true; setTimeout(() => { S.pending = false; draw(); }, 0); }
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
    const start = performance.now();
    const n = f.ids.length, lost = f.alive.filter((a) => !a).length;
    // the DOM only where it changed: a change costs a style pass over the whole page (250 table rows)
    text("t", f.t === null ? "-" : f.t.toFixed(2));
    text("count", String(n));
    text("lost", String(lost));
    text("sep", f.sep === null ? "-" : `${f.sep.toFixed(3)} m` + (f.sep_pair.length ? ` (${f.sep_pair.join("-")})` : ""));
    const dcap = f.dk.length && !f.dk[0].includes("-")
      ? (f.dk[0] === "min" ? "d<sub>min</sub>: the closest followers, m" : "d<sub>ij</sub>: each follower to its nearest follower, m")
      : "d<sub>ij</sub>: between followers, m";
    if (S.dcap !== dcap) { $("dcap").innerHTML = dcap; S.dcap = dcap; }
    const trail = trailFrames(f);
    view($("top"), f, trail, ["east, m", "north, m"], true);
    view($("side"), f, trail, ["east, m", "altitude, m"], false);
    plot($("plotR"), "R", f);
    plot($("plotD"), "d", f);
    plot($("plotE"), "err", f);
    if (S.meta.kind === "replay" || S.ended || start - S.tableAt >= TABLE_MS) { table(f); S.tableAt = start; }
    S.draws++;
    S.drawMs += performance.now() - start;    // total: the tests read the mean cost of a draw
  }

  function trailFrames(f) {
    let k0 = S.cur;
    while (k0 > 0 && S.frames[k0 - 1].t >= f.t - TRAIL_S) k0--;
    const points = Math.max(10, Math.min(60, TRAIL_SEGMENTS / Math.max(1, f.ids.length)));
    const every = Math.ceil((S.cur - k0 + 1) / points), out = [];
    for (let k = S.cur; k >= k0; k -= every) out.push(S.frames[k]);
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

  // a view of the swarm: from above (top: east right, north up) or from the south (east right, altitude up)
  function view(cv, f, trail, axes, top) {
    const g = cv.getContext("2d"), W = cv.width, H = cv.height, pad = 34;
    g.clearRect(0, 0, W, H);
    const b = S.bounds;
    let x0 = b.e0, x1 = b.e1, y0 = top ? b.n0 : b.a0, y1 = top ? b.n1 : b.a1;
    if (!isFinite(x0)) return;
    const span = Math.max(x1 - x0, y1 - y0, 2) * 1.1, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    const k = Math.min((W - 2 * pad) / span, (H - 2 * pad) / (top ? span : Math.max(y1 - y0 + 1, 1) * 1.1));
    const X = (x) => W / 2 + (x - cx) * k, Y = (y) => H / 2 - (y - cy) * k;
    axesGrid(g, W, H, pad, X, Y, k, axes);
    // pixel coordinates of point i of a flat [n, e, d, ...] array (null: unknown), without allocating
    const has = (a, i) => a[3 * i] !== null;
    const px = (a, i) => X(a[3 * i + 1]), py = (a, i) => Y(top ? a[3 * i] : -a[3 * i + 2]);
    if (f.path) {
      g.setLineDash([6, 4]); g.strokeStyle = "#7b8794"; g.lineWidth = 1.2; g.beginPath();
      for (let i = 0; i * 3 < f.path.length; i++) i ? g.lineTo(px(f.path, i), py(f.path, i)) : g.moveTo(px(f.path, i), py(f.path, i));
      g.stroke(); g.setLineDash([]);
    }
    // one path per style, not one per vehicle: 250 vehicles are a few strokes and fills, not a thousand
    const trails = new Path2D(), lead = new Path2D(), targets = new Path2D(), crosses = new Path2D(), discs = new Map();
    f.ids.forEach((s) => {             // trails: the leader's thicker (it is the formation's path flown)
      const path = s === f.leader ? lead : trails;
      let on = false;
      for (const fr of trail) {
        const j = fr.row.get(s);
        if (j === undefined || !has(fr.pos, j)) { on = false; continue; }
        on ? path.lineTo(px(fr.pos, j), py(fr.pos, j)) : path.moveTo(px(fr.pos, j), py(fr.pos, j));
        on = true;
      }
    });
    g.lineWidth = 1; g.strokeStyle = "rgba(69,123,157,0.35)"; g.stroke(trails);
    g.lineWidth = 2; g.strokeStyle = "rgba(38,50,56,0.8)"; g.stroke(lead);
    const r = Math.max(2.5, Math.min(7, k * 0.15));
    f.ids.forEach((s, i) => {          // targets, the line to each, the discs by colour, the crosses
      const p = has(f.pos, i);
      if (has(f.tgt, i)) {
        const tx = px(f.tgt, i), ty = py(f.tgt, i);
        targets.rect(tx - r, ty - r, 2 * r, 2 * r);
        if (p) { targets.moveTo(px(f.pos, i), py(f.pos, i)); targets.lineTo(tx, ty); }
      }
      if (!p) return;
      const x = px(f.pos, i), y = py(f.pos, i), rr = s === f.leader ? r * 1.4 : r, c = colour(f, i);
      if (!discs.has(c)) discs.set(c, new Path2D());
      discs.get(c).moveTo(x + rr, y);
      discs.get(c).arc(x, y, rr, 0, 2 * Math.PI);
      if (!f.alive[i]) {               // lost: a cross over it, whatever the colouring
        crosses.moveTo(x - 2 * r, y - 2 * r); crosses.lineTo(x + 2 * r, y + 2 * r);
        crosses.moveTo(x + 2 * r, y - 2 * r); crosses.lineTo(x - 2 * r, y + 2 * r);
      }
    });
    g.lineWidth = 1; g.strokeStyle = "#9c6644"; g.stroke(targets);
    if (f.sep_pair.length === 2) {     // the closest pair
      const a = f.row.get(f.sep_pair[0]), c = f.row.get(f.sep_pair[1]);
      if (a !== undefined && c !== undefined && has(f.pos, a) && has(f.pos, c)) {
        g.strokeStyle = "#d62828"; g.setLineDash([2, 2]); g.beginPath();
        g.moveTo(px(f.pos, a), py(f.pos, a)); g.lineTo(px(f.pos, c), py(f.pos, c)); g.stroke(); g.setLineDash([]);
      }
    }
    for (const [c, path] of discs) { g.fillStyle = c; g.fill(path); }
    g.lineWidth = 2; g.strokeStyle = "#d62828"; g.stroke(crosses);
    g.font = "11px system-ui"; g.textBaseline = "bottom"; g.fillStyle = "#222";
    f.ids.forEach((s, i) => {
      if (has(f.pos, i) && (f.ids.length <= LABELS_UP_TO || !f.alive[i])) {
        g.fillText(f.alive[i] ? String(s) : `${s} lost`, px(f.pos, i) + r + 2, py(f.pos, i) - r);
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
  // Each plot's points are gathered as frames arrive (once per record tick), so a draw only strokes
  // them: per series {t, v}, and the band of all series (lowest, median, highest) drawn instead of
  // the lines once there are too many to tell apart.
  function addPoints(f) {
    if (f.mt === null || f.mt === S.lastMt) return;
    S.lastMt = f.mt;
    for (const [kind, [kf, vf]] of Object.entries(KINDS)) {
      const P = S.plots[kind], vals = [];
      f[kf].forEach((k, i) => {
        const v = f[vf][i];
        if (v === null) return;
        let s = P.series.get(String(k));
        if (!s) P.series.set(String(k), s = {t: [], v: []});
        s.t.push(f.mt); s.v.push(v); vals.push(v);
      });
      if (!vals.length) continue;
      vals.sort((x, y) => x - y);
      P.band.t.push(f.mt); P.band.lo.push(vals[0]); P.band.mid.push(vals[vals.length >> 1]); P.band.hi.push(vals[vals.length - 1]);
    }
  }
  function trimPoints(t0) {
    const cut = (o, keys) => {
      let i = 0;
      while (i < o.t.length && o.t[i] < t0) i++;
      if (i) for (const k of keys) o[k].splice(0, i);
    };
    for (const P of Object.values(S.plots)) {
      for (const [k, s] of P.series) { cut(s, ["t", "v"]); if (!s.t.length) P.series.delete(k); }
      cut(P.band, ["t", "lo", "mid", "hi"]);
    }
  }
  function seriesOf(kind, key) {
    const s = S.plots[kind].series.get(String(key));
    return s ? s.t.map((t, i) => [t, s.v[i]]) : [];
  }
  const hue = (key) => `hsl(${Math.round((parseInt(String(key).replace(/\D/g, "") || "0", 10) * 137.508) % 360)}, 65%, 42%)`;

  function plot(cv, kind, f) {
    const g = cv.getContext("2d"), W = cv.width, H = cv.height, L = 44, B = 18, T = 6, R = 8;
    const P = S.plots[kind], band = P.band, n = band.t.length;
    g.clearRect(0, 0, W, H);
    g.strokeStyle = "#ccc"; g.strokeRect(L, T, W - L - R, H - T - B);
    if (!n) { g.fillStyle = "#999"; g.fillText("no data yet", L + 8, T + 16); return; }
    let t0 = band.t[0], t1 = band.t[n - 1], v0 = Math.min(...band.lo), v1 = Math.max(...band.hi);
    if (t1 - t0 < 1e-6) t1 = t0 + 1;
    if (v1 - v0 < 1e-3) { v0 -= 0.005; v1 += 0.005; }
    const m = (v1 - v0) * 0.05; v0 -= m; v1 += m;
    const X = (t) => L + (t - t0) / (t1 - t0) * (W - L - R), Y = (v) => H - B - (v - v0) / (v1 - v0) * (H - T - B);
    g.fillStyle = "#666"; g.font = "10px system-ui";
    g.fillText(v1.toFixed(3), 2, T + 10); g.fillText(v0.toFixed(3), 2, H - B);
    g.fillText(`${t0.toFixed(1)} s`, L, H - 4); g.fillText(`${t1.toFixed(1)} s`, W - R - 44, H - 4);
    const every = Math.max(1, Math.floor(n / (W - L - R)));       // about one point a pixel
    const line = (ts, vs) => {
      g.beginPath(); g.moveTo(X(ts[0]), Y(vs[0]));
      for (let i = every; i < ts.length; i += every) g.lineTo(X(ts[i]), Y(vs[i]));
      g.lineTo(X(ts[ts.length - 1]), Y(vs[vs.length - 1])); g.stroke();
    };
    if (P.series.size <= MAX_LINES) {
      for (const [k, s] of P.series) { g.strokeStyle = hue(k); g.lineWidth = 1; line(s.t, s.v); }
      if (P.series.size <= 12) [...P.series.keys()].forEach((k, j) => { g.fillStyle = hue(k); g.fillText(k, W - R - 40, T + 12 + 11 * j); });
    } else {
      g.fillStyle = "rgba(69,123,157,0.25)"; g.beginPath(); g.moveTo(X(band.t[0]), Y(band.hi[0]));
      for (let i = every; i < n; i += every) g.lineTo(X(band.t[i]), Y(band.hi[i]));
      for (let i = n - 1; i >= 0; i -= every) g.lineTo(X(band.t[i]), Y(band.lo[i]));
      g.fill();
      g.strokeStyle = "#1d3557"; g.lineWidth = 1.5; line(band.t, band.mid);
      g.fillStyle = "#1d3557"; g.fillText(`${P.series.size} series: median, lowest to highest`, L + 6, T + 12);
    }
    if (S.meta.kind === "replay" && f.mt !== null) {   // the slider's instant
      g.strokeStyle = "#d62828"; g.lineWidth = 1; g.beginPath(); g.moveTo(X(f.mt), T); g.lineTo(X(f.mt), H - B); g.stroke();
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
