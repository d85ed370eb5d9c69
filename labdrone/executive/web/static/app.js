// LabDrone page: the live camera, the mission, the behaviour tree and the controls.
// Plain JavaScript, no build step. The server's protocol is described in
// labdrone/executive/web/server.py (WebSocket /ws: JSON messages and binary JPEG frames).
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const STATUS_NAME = { I: "not ticked", R: "running", S: "success", F: "failure" };
  const OUTLINE = "#00ff00"; // the tracked outline (also the video recording's colour)

  const token = new URLSearchParams(location.hash.slice(1)).get("token");
  let ws = null;
  let info = null;
  let requestId = 0;
  let statuses = "";
  let ended = false;
  let nodes = [];

  // ---------------------------------------------------------------- video
  const canvas = $("video");
  const ctx = canvas.getContext("2d");
  let lastFrame = null; // {bitmap, header}
  let decoding = false;
  let pending = null; // the newest frame that arrived while one was decoding
  let frames = 0;
  let rateT0 = performance.now();
  let rateN = 0;

  function onFrame(buffer) {
    const view = new DataView(buffer);
    const n = view.getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
    const jpeg = new Blob([new Uint8Array(buffer, 4 + n)], { type: "image/jpeg" });
    pending = { header, jpeg };
    if (!decoding) decodeNext();
  }

  function decodeNext() {
    if (!pending) return;
    const { header, jpeg } = pending;
    pending = null;
    decoding = true;
    createImageBitmap(jpeg).then((bitmap) => {
      if (lastFrame) lastFrame.bitmap.close();
      lastFrame = { bitmap, header };
      draw();
      frames += 1;
      rateN += 1;
      $("frame-seq").textContent = String(header.seq);
      $("camera-name").textContent = header.camera + " camera";
      const now = performance.now();
      if (now - rateT0 > 1000) {
        $("frame-rate").textContent = (1000 * rateN / (now - rateT0)).toFixed(1) + " fps";
        rateT0 = now;
        rateN = 0;
      }
    }).catch(() => {}).finally(() => { decoding = false; decodeNext(); });
  }

  function draw() {
    if (!lastFrame) return;
    const { bitmap, header } = lastFrame;
    if (canvas.width !== header.w || canvas.height !== header.h) {
      canvas.width = header.w;
      canvas.height = header.h;
    }
    ctx.drawImage(bitmap, 0, 0);
    if ($("raw").checked) return;
    if (header.corners) {
      // OpenCV pixel centres are at integers; the canvas' at +0.5
      ctx.strokeStyle = OUTLINE;
      ctx.lineWidth = 2;
      ctx.beginPath();
      header.corners.forEach(([x, y], i) => (i ? ctx.lineTo(x + 0.5, y + 0.5) : ctx.moveTo(x + 0.5, y + 0.5)));
      ctx.closePath();
      ctx.stroke();
      ctx.beginPath();
      ctx.arc(header.corners[0][0] + 0.5, header.corners[0][1] + 0.5, 4, 0, 2 * Math.PI);
      ctx.stroke();
    }
    const caption = (header.stage || "") + (header.target ? "  " + header.target : "") + "  t " + header.t.toFixed(1) + " s";
    const size = Math.max(11, Math.round(header.h / 24));
    ctx.font = size + "px sans-serif";
    const w = ctx.measureText(caption).width;
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, w + 10, size + 8);
    ctx.fillStyle = "#fff";
    ctx.fillText(caption, 5, size + 2);
  }
  $("raw").addEventListener("change", draw);

  // ---------------------------------------------------------------- mission
  function stageList(stages) {
    const ol = $("stages");
    ol.textContent = "";
    stages.forEach((name) => {
      const li = document.createElement("li");
      li.dataset.stage = name;
      li.textContent = name;
      const small = document.createElement("small");
      li.appendChild(small);
      ol.appendChild(li);
    });
  }

  function fmt(v, digits, unit) {
    return v === null || v === undefined ? "-" : v.toFixed(digits) + (unit || "");
  }

  function onState(s) {
    $("stage").textContent = s.stage;
    $("failsafe").textContent = s.failsafe ? "failsafe: " + s.failsafe : "";
    const seen = new Map();
    s.stage_log.forEach(([t, name], i) => {
      const next = i + 1 < s.stage_log.length ? s.stage_log[i + 1][0] : s.t;
      seen.set(name, (seen.get(name) || 0) + (next - t));
    });
    const order = info ? info.stages : [];
    const current = order.indexOf(s.stage);
    document.querySelectorAll("#stages li").forEach((li) => {
      const i = order.indexOf(li.dataset.stage);
      li.classList.toggle("current", li.dataset.stage === s.stage);
      li.classList.toggle("done", seen.has(li.dataset.stage) && li.dataset.stage !== s.stage && (current < 0 || i < current));
      li.querySelector("small").textContent = seen.has(li.dataset.stage) ? seen.get(li.dataset.stage).toFixed(0) + " s" : "";
    });
    const goal = s.centred_goal_s;
    $("centred").textContent = goal === null ? fmt(s.centred_s, 1, " s") : fmt(s.centred_s, 1) + " / " + fmt(goal, 0, " s");
    $("centred-bar").value = goal ? Math.min(1, s.centred_s / goal) : 0;
    $("instrument-now").textContent = s.instrument + " (" + fmt(s.inspect_s, 0, " s") + ")";
    $("tracking").textContent = s.tracking + (s.track_target ? " " + s.track_target : "") +
      (s.track_method ? " (" + s.track_method + " " + fmt(s.track_score, 2) + ")" : "");
    $("battery").textContent = s.battery === null ? "-" : (100 * s.battery).toFixed(0) + " %";
    $("battery-bar").value = s.battery || 0;
    $("source").textContent = s.source + " (in charge: " + s.source_mode + ")";
    $("height").textContent = fmt(s.z, 2, " m");
    $("control-state").textContent = s.control_state || "-";
    $("clock").textContent = fmt(s.t, 1, " s");
    if (s.student_state !== null) {
      $("student-panel").hidden = false;
      $("student-state").textContent = s.student_state;
      const body = $("student-masses").tBodies[0];
      body.textContent = "";
      Object.entries(s.student_masses || {}).sort((a, b) => b[1] - a[1]).slice(0, 8).forEach(([k, m]) => {
        const tr = body.insertRow();
        tr.insertCell().textContent = k;
        tr.insertCell().textContent = m.toFixed(3);
        const bar = document.createElement("span");
        bar.className = "massbar";
        bar.style.width = Math.round(120 * m) + "px";
        tr.insertCell().appendChild(bar);
      });
    }
    colourTree(s.statuses);
  }

  // ---------------------------------------------------------------- tree
  function loadTree() {
    fetch("/tree.svg").then((r) => (r.ok ? r.text() : Promise.reject(r.status))).then((text) => {
      const doc = new DOMParser().parseFromString(text, "image/svg+xml");
      const svg = document.importNode(doc.documentElement, true);
      $("tree").textContent = "";
      $("tree").appendChild(svg);
      nodes = [];
      for (let k = 0; ; k++) {
        const g = svg.getElementById ? svg.getElementById("n" + k) : svg.querySelector("#n" + k);
        if (!g) break;
        nodes.push(g);
      }
      const s = statuses;
      statuses = "";
      colourTree(s);
    }).catch(() => { $("tree").textContent = "no tree drawing for this session"; });
  }

  function colourTree(next) {
    if (!next || !nodes.length) { statuses = next || statuses; return; }
    let deepest = -1;
    for (let k = 0; k < next.length && k < nodes.length; k++) {
      const c = next[k];
      if (c === "R") deepest = k;
      if (c !== statuses[k]) {
        const g = nodes[k];
        g.classList.remove("s-I", "s-R", "s-S", "s-F");
        g.classList.add("s-" + c);
        g.dataset.status = STATUS_NAME[c];
      }
    }
    statuses = next;
    if (deepest >= 0 && $("tree-follow").checked && !$("tree-fit").checked) {
      const box = nodes[deepest].getBBox();
      const wrap = $("tree");
      wrap.scrollLeft = Math.max(0, box.x + box.width / 2 - wrap.clientWidth / 2);
      wrap.scrollTop = Math.max(0, box.y + box.height / 2 - wrap.clientHeight / 2);
    }
  }
  $("tree-fit").addEventListener("change", (e) => $("tree").classList.toggle("fit", e.target.checked));

  // ---------------------------------------------------------------- access, acks
  function onAccess(a) {
    $("access").textContent = a.message;
    $("access").dataset.role = a.role;
  }

  function ack(m) {
    const li = document.createElement("li");
    const what = m.summary || (m.command || "").replace(/_/g, " ");
    const result = document.createElement("span");
    result.className = "result r-" + m.result;
    result.textContent = m.result.replace(/_/g, " ").toLowerCase();
    li.appendChild(document.createTextNode(new Date().toLocaleTimeString() + " " + what + ": "));
    li.appendChild(result);
    if (m.reason) {
      const reason = document.createElement("span");
      reason.className = "reason";
      reason.textContent = " - " + m.reason;
      li.appendChild(reason);
    }
    li.dataset.id = m.id === null || m.id === undefined ? "" : String(m.id);
    li.dataset.result = m.result;
    $("acks").prepend(li);
  }

  function send(body) {
    if (!ws || ws.readyState !== WebSocket.OPEN) {
      ack({ command: body.command, result: "REFUSED", reason: "not connected to the drone" });
      return;
    }
    requestId += 1;
    ws.send(JSON.stringify(Object.assign({ op: "command", id: requestId }, body)));
  }

  $("start-form").addEventListener("submit", (e) => {
    e.preventDefault();
    send({ command: "start", instrument: $("instrument").value, inspect_s: Number($("inspect-s").value) });
  });
  $("btn-call").addEventListener("click", () => send({ command: "call_teacher" }));
  $("btn-release").addEventListener("click", () => send({ command: "release_teacher" }));
  $("btn-home").addEventListener("click", () => send({ command: "go_home" }));
  $("btn-emergency").addEventListener("click", () => send({ command: "emergency_land" }));

  // ---------------------------------------------------------------- replay
  let replayEnd = 0;
  function onReplay(r) {
    replayEnd = r.t_end;
    $("seek").max = String(r.t_end - r.t_start);
    $("seek").dataset.t0 = String(r.t_start);
    if (!$("seek").matches(":active")) $("seek").value = String(r.t - r.t_start);
    $("replay-time").textContent = (r.t - r.t_start).toFixed(1) + " / " + (r.t_end - r.t_start).toFixed(1) + " s";
    $("btn-play").textContent = r.playing ? "Pause" : "Play";
    $("btn-play").dataset.playing = r.playing ? "1" : "";
  }
  $("btn-play").addEventListener("click", () => {
    if (ws) ws.send(JSON.stringify({ op: "replay", action: $("btn-play").dataset.playing ? "pause" : "play" }));
  });
  $("seek").addEventListener("change", () => {
    const t = Number($("seek").dataset.t0 || 0) + Number($("seek").value);
    if (ws) ws.send(JSON.stringify({ op: "replay", action: "seek", t }));
  });
  $("speed").addEventListener("change", () => {
    if (ws) ws.send(JSON.stringify({ op: "replay", action: "speed", speed: Number($("speed").value) }));
  });

  // ---------------------------------------------------------------- connection
  function onHello(m) {
    info = m.info;
    $("lab").textContent = info.lab;
    $("mode").textContent = info.mode === "replay" ? "replay of " + (info.record || "a record") : "live";
    stageList(info.stages);
    const select = $("instrument");
    if (!select.options.length) {
      info.instruments.forEach((name) => select.add(new Option(name, name)));
      if (info.inspect_s !== null) $("inspect-s").value = String(Math.round(info.inspect_s));
    }
    const replay = info.mode === "replay";
    $("replay-panel").hidden = !replay;
    $("controls-panel").hidden = replay;
    if (m.access) onAccess(m.access);
    if (replay) onAccess({ role: "watcher", message: "Replaying a finished flight record." });
    if (m.token_error) {
      $("access").textContent = m.token_error + " - you watch.";
      $("access").dataset.role = "watcher";
    }
    if (!nodes.length) loadTree();
  }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(scheme + "//" + location.host + "/ws");
    ws.binaryType = "arraybuffer";
    ws.onopen = () => {
      $("conn").textContent = "online";
      $("conn").classList.add("online");
      ws.send(JSON.stringify({ op: "hello", token }));
    };
    ws.onmessage = (e) => {
      if (typeof e.data !== "string") { onFrame(e.data); return; }
      const m = JSON.parse(e.data);
      if (m.type === "state") onState(m);
      else if (m.type === "hello") onHello(m);
      else if (m.type === "access") onAccess(m);
      else if (m.type === "ack") ack(m);
      else if (m.type === "replay") onReplay(m);
      else if (m.type === "error") ack({ command: "message", result: "REFUSED", reason: m.message });
      else if (m.type === "refused") { ended = true; $("access").textContent = m.message; }
    };
    ws.onclose = (e) => {
      $("conn").textContent = "offline";
      $("conn").classList.remove("online");
      if (e.code === 1001) {
        ended = true;
        $("access").textContent = "The run has ended: the drone's executive closed the page.";
        $("access").dataset.role = "none";
      }
      if (!ended) setTimeout(connect, 2000);
    };
  }
  connect();
})();
