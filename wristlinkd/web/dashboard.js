// wristlinkd live dashboard: the status pushes of /v1/live (ten a second),
// drawn with plain SVG and canvas. Read-only, except the emergency hold,
// which needs the pairing token. Nothing is fetched from anywhere but this
// daemon; the diagram comes from /machine.json, which the daemon generates
// from its one transition table.
import qrcode from './vendor/qrcode.mjs';

const $ = (id) => document.getElementById(id);
const SVG = 'http://www.w3.org/2000/svg';
const PLOT_WINDOW_MS = 10000;
const TRAIL = 600;
const COLORS = ['#ff7b72', '#3fb950', '#58a6ff'];
const PANELS = [
  { title: 'orientation (rad)', names: ['roll', 'pitch', 'yaw'], minSpan: 0.5 },
  { title: 'acceleration (m/s²)', names: ['ax', 'ay', 'az'], minSpan: 2 },
  { title: 'linear acceleration (m/s²)', names: ['lx', 'ly', 'lz'], minSpan: 1 },
];

const view = {
  snapshots: 0,
  last: null,
  states: [],
  machine: null,
  pairUrl: '',
  holdReplies: [],
};
window.wristlinkDashboard = view;

// -- the state diagram --------------------------------------------------------

const diagram = { nodes: new Map(), edges: [] };

function el(name, attrs = {}, parent = null) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  if (parent) parent.appendChild(node);
  return node;
}

function layers(machine) {
  // Columns by breadth-first distance from the initial state.
  const depth = new Map([[machine.initial, 0]]);
  const todo = [machine.initial];
  while (todo.length) {
    const from = todo.shift();
    for (const e of machine.edges) {
      if (e.from === from && !depth.has(e.to)) {
        depth.set(e.to, depth.get(from) + 1);
        todo.push(e.to);
      }
    }
  }
  for (const s of machine.states) if (!depth.has(s.name)) depth.set(s.name, 0);
  const columns = [];
  for (const s of machine.states) {
    const d = depth.get(s.name);
    (columns[d] = columns[d] || []).push(s);
  }
  return columns;
}

function drawMachine(machine) {
  const svg = $('machine');
  svg.replaceChildren();
  const [W, H] = [780, 420];
  const [nodeW, nodeH] = [118, 40];
  const defs = el('defs', {}, svg);
  for (const [id, color] of [['arrow', '#6e7681'], ['arrow-taken', '#3fb950']]) {
    const m = el('marker', { id, viewBox: '0 0 10 10', refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: 'auto-start-reverse' }, defs);
    el('path', { d: 'M0,0 L10,5 L0,10 z', fill: color }, m);
  }
  const columns = layers(machine);
  const step = (W - 2 * 24 - nodeW) / Math.max(1, columns.length - 1);
  columns.forEach((column, i) => {
    column.forEach((s, k) => {
      diagram.nodes.set(s.name, {
        x: 24 + nodeW / 2 + i * step,
        y: (H * (k + 1)) / (column.length + 1),
        spec: s,
      });
    });
  });
  const edgeLayer = el('g', {}, svg);
  const nodeLayer = el('g', {}, svg);
  const has = (a, b) => machine.edges.some((e) => e.from === a && e.to === b);
  const degree = (name) => machine.edges.filter((e) => e.from === name || e.to === name).length;
  for (const e of machine.edges) {
    const a = diagram.nodes.get(e.from);
    const b = diagram.nodes.get(e.to);
    if (!a || !b) continue;
    const [dx, dy] = [b.x - a.x, b.y - a.y];
    const len = Math.hypot(dx, dy) || 1;
    const [nx, ny] = [-dy / len, dx / len]; // left of the direction of travel
    // A pair (a -> b and b -> a) is two parallel lines, each offset to its
    // own left, with its label outside it; the label sits toward the end
    // with fewer edges, where neighbouring lines are furthest apart.
    const shift = has(e.to, e.from) ? 5 : 0;
    const a2 = { x: a.x + nx * shift, y: a.y + ny * shift };
    const b2 = { x: b.x + nx * shift, y: b.y + ny * shift };
    const p0 = border(a2, b2, nodeW, nodeH, a);
    const p1 = border(b2, a2, nodeW, nodeH, b);
    const g = el('g', { class: 'edge', 'data-from': e.from, 'data-to': e.to }, edgeLayer);
    el('path', { d: `M${p0.x},${p0.y} L${p1.x},${p1.y}`, 'marker-end': 'url(#arrow)' }, g);
    const t = degree(e.from) > degree(e.to) ? 0.62 : degree(e.from) < degree(e.to) ? 0.38 : 0.5;
    const out = shift ? 11 : 9;
    const mid = {
      x: p0.x + (p1.x - p0.x) * t + nx * out * (shift ? 1 : -1),
      y: p0.y + (p1.y - p0.y) * t + ny * out * (shift ? 1 : -1) + 4,
    };
    const label = el('text', { x: mid.x, y: mid.y }, g);
    label.textContent = e.label;
    diagram.edges.push({ ...e, g });
  }
  for (const [name, n] of diagram.nodes) {
    const cls = 'node' + (n.spec.motion !== 'none' ? ' motion' : '');
    const g = el('g', { class: cls, 'data-state': name }, nodeLayer);
    el('rect', { x: n.x - nodeW / 2, y: n.y - nodeH / 2, width: nodeW, height: nodeH, rx: 10 }, g);
    const t = el('text', { x: n.x, y: n.y }, g);
    t.textContent = name.replace(/_/g, ' ');
    const tip = el('title', {}, g);
    tip.textContent = `${name}: ${n.spec.what} (motion: ${n.spec.motion})`;
    n.g = g;
  }
}

function border(from, toward, w, h, box) {
  // Where the line from `from` toward a point leaves the node's box.
  const [dx, dy] = [toward.x - from.x, toward.y - from.y];
  const tx = (w / 2 - Math.sign(dx) * (from.x - box.x)) / Math.abs(dx || 1e-9);
  const ty = (h / 2 - Math.sign(dy) * (from.y - box.y)) / Math.abs(dy || 1e-9);
  const t = Math.min(tx, ty, 1);
  return { x: from.x + dx * t, y: from.y + dy * t };
}

let shownState = null;

function showMachine(s) {
  if (s.state === shownState) return;
  const previous = shownState;
  shownState = s.state;
  view.states.push(s.state);
  for (const [name, n] of diagram.nodes) n.g.classList.toggle('current', name === s.state);
  for (const e of diagram.edges) {
    const taken = e.from === previous && e.to === s.state;
    e.g.classList.toggle('taken', taken);
    e.g.querySelector('path').setAttribute('marker-end', taken ? 'url(#arrow-taken)' : 'url(#arrow)');
  }
}

// -- score bars (a correlation or a probability per label) -----------------------

function showScores(s) {
  const box = $('scores');
  const theta = s.threshold;
  $('threshold').textContent = theta == null ? '' : `θ = ${theta.toFixed(2)}`;
  const labels = Object.keys(s.scores || {}).sort();
  if (!labels.length) {
    box.textContent = 'no recogniser scores';
    return;
  }
  if (box.dataset.labels !== labels.join()) {
    box.replaceChildren();
    for (const label of labels) {
      const row = document.createElement('div');
      row.className = 'score';
      row.dataset.label = label;
      row.innerHTML = '<span class="name"></span><span class="track"><span class="fill"></span><span class="theta"></span></span><span class="value"></span>';
      row.querySelector('.name').textContent = label;
      box.appendChild(row);
    }
    box.dataset.labels = labels.join();
  }
  const last = s.last_detection ? s.last_detection.label : null;
  // A gesture the machine refused is amber, never green (status last_answer).
  const answer = s.last_answer;
  const refused = answer && !answer.accepted;
  for (const row of box.children) {
    const v = s.scores[row.dataset.label];
    const clipped = Math.max(0, Math.min(1, v));
    row.querySelector('.fill').style.width = `${100 * clipped}%`;
    row.querySelector('.theta').style.left = theta == null ? '-10px' : `calc(${100 * Math.max(0, Math.min(1, theta))}% - 1px)`;
    row.querySelector('.value').textContent = v.toFixed(2);
    row.classList.toggle('over', theta != null && v >= theta);
    row.classList.toggle('last', row.dataset.label === last && !refused);
    row.classList.toggle('refused', row.dataset.label === last && !!refused);
  }
  const detection = $('detection');
  detection.classList.toggle('warn', !!refused);
  detection.textContent = s.last_detection
    ? `last detection: ${s.last_detection.label} (score ${s.last_detection.score.toFixed(2)})`
      + (refused ? ` · refused: ${answer.message || answer.gesture}` : answer ? ' · taken' : '')
    : 'no gesture yet';
}

// -- the nine signals ---------------------------------------------------------

const CAPACITY = 4096;
const plot = { t: new Float64Array(CAPACITY), v: new Float64Array(CAPACITY * 9), start: 0, count: 0, lastT: -Infinity, names: [] };

function ingest(signals) {
  if (!signals || !signals.t_ms.length) return;
  plot.names = signals.names;
  signals.t_ms.forEach((t, i) => {
    if (t < plot.lastT - 2000) { plot.count = 0; plot.lastT = -Infinity; } // a new session
    if (!(t > plot.lastT)) return;
    const k = (plot.start + plot.count) % CAPACITY;
    plot.t[k] = t;
    plot.v.set(signals.values[i], k * 9);
    if (plot.count < CAPACITY) plot.count += 1;
    else plot.start = (plot.start + 1) % CAPACITY;
    plot.lastT = t;
  });
}

function drawSignals() {
  const canvas = $('signals');
  const ctx = canvas.getContext('2d');
  const [W, H] = [canvas.width, canvas.height];
  ctx.clearRect(0, 0, W, H);
  const ph = H / PANELS.length;
  const left = 44;
  const end = plot.lastT;
  PANELS.forEach((panel, p) => {
    const top = p * ph + 16;
    const h = ph - 24;
    const cols = panel.names.map((n) => plot.names.indexOf(n));
    let lo = Infinity;
    let hi = -Infinity;
    for (let i = 0; i < plot.count; i += 1) {
      const k = (plot.start + i) % CAPACITY;
      if (plot.t[k] < end - PLOT_WINDOW_MS) continue;
      for (const c of cols) {
        if (c < 0) continue;
        const v = plot.v[k * 9 + c];
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
    if (!Number.isFinite(lo)) { lo = -panel.minSpan / 2; hi = panel.minSpan / 2; }
    if (hi - lo < panel.minSpan) { const m = (hi + lo) / 2; lo = m - panel.minSpan / 2; hi = m + panel.minSpan / 2; }
    const y = (v) => top + h - ((v - lo) / (hi - lo)) * h;
    const x = (t) => left + ((t - (end - PLOT_WINDOW_MS)) / PLOT_WINDOW_MS) * (W - left - 8);
    ctx.strokeStyle = '#30363d';
    ctx.strokeRect(left, top, W - left - 8, h);
    ctx.fillStyle = '#8b949e';
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillText(panel.title, left + 4, top - 4);
    ctx.fillText(hi.toFixed(1), 2, top + 10);
    ctx.fillText(lo.toFixed(1), 2, top + h);
    panel.names.forEach((name, j) => {
      ctx.fillStyle = COLORS[j];
      ctx.fillText(name, W - 130 + j * 40, top - 4);
    });
    cols.forEach((c, j) => {
      if (c < 0) return;
      ctx.strokeStyle = COLORS[j];
      ctx.lineWidth = 1.3;
      ctx.beginPath();
      let first = true;
      for (let i = 0; i < plot.count; i += 1) {
        const k = (plot.start + i) % CAPACITY;
        const t = plot.t[k];
        if (t < end - PLOT_WINDOW_MS) continue;
        const [px, py] = [x(t), y(plot.v[k * 9 + c])];
        if (first) { ctx.moveTo(px, py); first = false; } else ctx.lineTo(px, py);
      }
      ctx.stroke();
    });
  });
}

// -- the vehicle ------------------------------------------------------------------

const trail = [];

function drawVehicle(s) {
  const v = s.vehicle;
  const pos = v.position_ned_m;
  if (pos) {
    const lastPoint = trail[trail.length - 1];
    if (!lastPoint || Math.hypot(pos[0] - lastPoint[0], pos[1] - lastPoint[1]) > 0.02) trail.push(pos);
    if (trail.length > TRAIL) trail.shift();
  }
  const canvas = $('topview');
  const ctx = canvas.getContext('2d');
  const [W, H] = [canvas.width, canvas.height];
  ctx.clearRect(0, 0, W, H);
  let span = 5;
  for (const [n, e] of trail) span = Math.max(span, Math.abs(n) * 1.2, Math.abs(e) * 1.2);
  const scale = (W / 2 - 10) / span;
  const sx = (e) => W / 2 + e * scale;
  const sy = (n) => H / 2 - n * scale;
  const grid = niceStep(span / 2);
  ctx.strokeStyle = '#21262d';
  ctx.lineWidth = 1;
  for (let g = -Math.floor(span / grid) * grid; g <= span; g += grid) {
    ctx.beginPath(); ctx.moveTo(sx(g), 0); ctx.lineTo(sx(g), H); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(0, sy(g)); ctx.lineTo(W, sy(g)); ctx.stroke();
  }
  ctx.fillStyle = '#8b949e';
  ctx.font = '11px system-ui, sans-serif';
  ctx.fillText('N', W / 2 - 4, 12);
  ctx.fillText(`grid ${grid} m`, 6, H - 6);
  ctx.strokeStyle = '#8b949e';
  ctx.strokeRect(sx(0) - 4, sy(0) - 4, 8, 8); // home
  if (trail.length > 1) {
    ctx.strokeStyle = '#58a6ff';
    ctx.beginPath();
    trail.forEach(([n, e], i) => (i ? ctx.lineTo(sx(e), sy(n)) : ctx.moveTo(sx(e), sy(n))));
    ctx.stroke();
  }
  if (pos) {
    const yaw = v.yaw_rad || 0; // NED: 0 north, clockwise positive
    const [cx, cy] = [sx(pos[1]), sy(pos[0])];
    const pt = (r, a) => [cx + r * Math.sin(yaw + a), cy - r * Math.cos(yaw + a)];
    ctx.fillStyle = v.airborne ? '#3fb950' : '#e6edf3';
    ctx.beginPath();
    ctx.moveTo(...pt(11, 0));
    ctx.lineTo(...pt(8, 2.5));
    ctx.lineTo(...pt(8, -2.5));
    ctx.closePath();
    ctx.fill();
  }
  drawAltitude(v.height_m, s.envelope);
  $('mode').textContent = v.mode ? `${v.mode}${v.armed ? ' · armed' : ''}${v.airborne ? ' · airborne' : ''}` : '';
  const where = pos ? `N ${pos[0].toFixed(1)} m, E ${pos[1].toFixed(1)} m` : 'no position yet';
  const battery = v.battery_fraction == null ? '' : ` · battery ${Math.round(100 * v.battery_fraction)} %`;
  $('vehicle-line').textContent = `${where} · height ${fmt(v.height_m, 2)} m · yaw ${fmt(v.yaw_rad == null ? null : v.yaw_rad / (Math.PI / 180), 0)}°${battery}`;
}

function niceStep(x) {
  const p = 10 ** Math.floor(Math.log10(x));
  for (const m of [1, 2, 5, 10]) if (m * p >= x) return m * p;
  return 10 * p;
}

function drawAltitude(h, env) {
  const canvas = $('altitude');
  const ctx = canvas.getContext('2d');
  const [W, H] = [canvas.width, canvas.height];
  ctx.clearRect(0, 0, W, H);
  const top = Math.max(3, (env.max_height_m || 0) * 1.15, (h || 0) + 1);
  const y = (m) => H - 8 - (Math.max(0, m) / top) * (H - 20);
  ctx.fillStyle = '#21262d';
  ctx.fillRect(18, y(top), 18, y(0) - y(top));
  if (h != null) {
    const inside = h >= env.min_height_m && (env.max_height_m == null || h <= env.max_height_m);
    ctx.fillStyle = inside ? '#3fb950' : '#d29922';
    ctx.fillRect(18, y(h), 18, y(0) - y(h));
  }
  ctx.font = '11px system-ui, sans-serif';
  for (const [m, name] of [[env.min_height_m, 'hm'], [env.max_height_m, 'hM']]) {
    if (m == null) continue;
    ctx.strokeStyle = '#d29922';
    ctx.beginPath(); ctx.moveTo(12, y(m)); ctx.lineTo(42, y(m)); ctx.stroke();
    ctx.fillStyle = '#d29922';
    ctx.fillText(`${name} ${m}`, 40, y(m) + 4);
  }
  ctx.fillStyle = '#8b949e';
  ctx.fillText('height', 12, 10);
}

// -- text panels ------------------------------------------------------------------

const fmt = (v, digits) => (v == null || !Number.isFinite(v) ? '–' : v.toFixed(digits));

function rows(table, data) {
  table.replaceChildren();
  for (const [k, v, cls] of data) {
    const tr = document.createElement('tr');
    const a = document.createElement('td');
    const b = document.createElement('td');
    a.textContent = k;
    b.textContent = v;
    if (cls) b.className = cls;
    tr.append(a, b);
    table.appendChild(tr);
  }
}

function pill(id, cls, text) {
  const p = $(id);
  p.className = 'pill ' + cls;
  p.textContent = text;
}

function showText(s) {
  $('state-pill').textContent = s.state.replace(/_/g, ' ');
  $('phase').textContent = s.phase && s.phase !== 'idle' ? `(${s.phase.replace(/_/g, ' ')})` : '';
  const v = s.vehicle;
  pill('vehicle-pill', v.link_ok ? (v.ready ? 'ok' : 'warn') : 'bad', v.link_ok ? (v.ready ? 'vehicle ready' : 'vehicle not ready') : 'vehicle link lost');
  const w = s.watch || { peers: [], pilot: null };
  pill('watch-pill', s.watch_lost ? 'bad' : w.pilot ? 'ok' : 'off', s.watch_lost ? 'watch lost' : w.pilot ? 'pilot connected' : 'no pilot');
  const h = s.haptic || { level: 0, kind: 'stop' };
  // Cues go to the pilot's watch: with none connected nothing vibrates.
  const felt = w.pilot ? h.level : 0;
  $('haptic-level').style.width = `${Math.round(100 * Math.max(0, Math.min(1, felt)))}%`;
  $('haptic-line').textContent = !w.pilot ? 'no watch connected'
    : h.level > 0 ? `${h.kind}, level ${h.level.toFixed(2)}` : 'none';
  const sp = s.setpoint;
  const pose = s.pose_rad;
  const deg = (r) => fmt(r == null ? null : r / (Math.PI / 180), 0);
  $('setpoint').textContent = `fwd ${fmt(sp.forward_m_s, 2)} left ${fmt(sp.left_m_s, 2)} up ${fmt(sp.up_m_s, 2)} m/s · yaw ${fmt(sp.yaw_rate_rad_s, 2)} rad/s`
    + (pose ? ` · pose r ${deg(pose.roll)}° p ${deg(pose.pitch)}° y ${deg(pose.yaw)}°` : '');
  const peers = (w.peers || []).map((p) => `${p.watch_id} (${p.transport}, ${p.role}, ${p.samples})`).join(', ');
  const rejected = Object.entries(w.rejected || {}).map(([k, n]) => `${k} ${n}`).join(', ');
  rows($('links'), [
    ['vehicle', v.link_ok ? 'link ok' : 'link lost', v.link_ok ? 'ok' : 'bad'],
    ['ready', v.ready ? 'yes' : `no: ${v.ready_reason || '?'}`, v.ready ? 'ok' : 'warn'],
    ['watches', peers || 'none', w.pilot ? 'ok' : ''],
    ...streamRows(w),
    ['watch link', s.watch_lost ? 'lost: holding' : w.pilot ? 'fresh' : '–', s.watch_lost ? 'bad' : ''],
    ['failsafe', s.failsafe ? 'latched (re-engage with circle)' : 'off', s.failsafe ? 'bad' : ''],
    ['rejected', rejected || 'none', rejected ? 'warn' : ''],
  ]);
  const c = s.counters;
  rows($('counters'), [
    ['control ticks', String(c.ticks)],
    ['samples in', String(c.samples_in)],
    ['samples dropped', String(c.samples_dropped)],
    ['samples accepted', String(w.samples_accepted ?? '–')],
    ['observer samples', String(w.samples_ignored ?? '–')],
    ['faults', String(c.faults), c.faults ? 'bad' : ''],
  ]);
  $('status-line').textContent = s.last_gesture ? `last gesture: ${s.last_gesture}` : '';
}

// What each watch streams (rate, sensors) and what its person must change:
// the stream check's and the app adapters' lines, as the log has them.
function streamRows(w) {
  const out = [];
  const shown = new Set();
  for (const st of w.streams || []) {
    const rate = st.rate_hz == null ? 'measuring…' : `${st.rate_hz.toFixed(1)} samples/s`;
    const sensors = st.sensors.length ? `, ${st.sensors.join(' ')}` : '';
    out.push([st.watch_id, `${st.via} · ${rate}${sensors}`, st.warnings.length ? 'warn' : 'ok']);
    for (const text of st.warnings) {
      out.push(['  to do', text, 'warn']);
      shown.add(text);
    }
  }
  const connected = new Set((w.streams || []).map((st) => st.peer));
  for (const n of (w.notices || []).slice(-3)) {
    if (!n.warning || shown.has(n.text) || connected.has(n.peer)) continue;
    out.push([n.watch_id || n.peer, n.text, 'warn']);
    shown.add(n.text);
  }
  view.streamRows = out;
  return out;
}

// -- pairing ------------------------------------------------------------------------

function defaultHost(page) {
  const loopback = (h) => h === 'localhost' || h.startsWith('127.') || h === '::1' || h === '[::1]';
  if (!loopback(location.hostname)) return location.hostname;
  if (page && page.host && !['0.0.0.0', '::', ''].includes(page.host)) return page.host;
  // The self-signed certificate's LAN addresses: one the phone can reach.
  if (page && page.addresses && page.addresses.length) return page.addresses[0];
  return location.hostname;
}

function showPairing() {
  const page = view.last && view.last.watch_page;
  const token = $('token').value;
  const hostInput = $('pair-host');
  if (page && !hostInput.value) hostInput.value = defaultHost(page);
  const qr = $('qr');
  if (!page) {
    $('pair-url').textContent = 'the WebSocket listener is off';
    qr.hidden = true;
    return;
  }
  const host = hostInput.value.includes(':') && !hostInput.value.startsWith('[') ? `[${hostInput.value}]` : hostInput.value;
  const base = `${page.scheme}://${host}:${page.port}${page.path}`;
  $('pair-warning').textContent = page.scheme !== 'https' && !/^(localhost|127\.|\[::1\])/.test(host)
    ? 'A phone needs https:// for motion sensors: set [watch] tls_self_signed = true (or tls_cert_file and tls_key_file).'
    : '';
  $('pair-cert').textContent = page.certificate
    ? `Self-signed: the phone warns once (Android Chrome: Advanced, Proceed); an iPhone must first install and trust ${page.scheme}://${host}:${page.port}${page.certificate} (SHA-256 ${page.fingerprint_sha256.slice(0, 23)}…).`
    : '';
  if (!token) {
    $('pair-url').textContent = base;
    qr.hidden = true;
    view.pairUrl = '';
    return;
  }
  const url = `${base}#token=${encodeURIComponent(token)}`;
  if (url === view.pairUrl) return;
  view.pairUrl = url;
  $('pair-url').textContent = `${base}#token=•••`;
  const code = qrcode(0, 'M');
  code.addData(url, 'Byte');
  code.make();
  const n = code.getModuleCount();
  const quiet = 4;
  const cell = Math.max(2, Math.floor(qr.width / (n + 2 * quiet)));
  const size = cell * (n + 2 * quiet);
  qr.width = size;
  qr.height = size;
  const ctx = qr.getContext('2d');
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, size, size);
  ctx.fillStyle = '#000';
  for (let r = 0; r < n; r += 1) {
    for (let c = 0; c < n; c += 1) {
      if (code.isDark(r, c)) ctx.fillRect((c + quiet) * cell, (r + quiet) * cell, cell, cell);
    }
  }
  qr.hidden = false;
}

// -- the live link --------------------------------------------------------------------

let live = null;

function connect() {
  const scheme = location.protocol === 'https:' ? 'wss:' : 'ws:';
  live = new WebSocket(`${scheme}//${location.host}/v1/live`);
  live.onopen = () => pill('live', 'ok', 'live');
  live.onclose = () => {
    pill('live', 'bad', 'daemon unreachable: retrying');
    live = null;
    setTimeout(connect, 1000);
  };
  live.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (_) { return; }
    if (msg.type === 'status') onStatus(msg);
    else if (msg.type === 'hold' || msg.type === 'error') onHoldReply(msg);
  };
}

function onStatus(s) {
  view.snapshots += 1;
  view.last = s;
  ingest(s.signals);
  if (view.machine) showMachine(s);
  showScores(s);
  showText(s);
  drawVehicle(s);
  drawSignals();
  if (view.snapshots === 1) showPairing();
}

function onHoldReply(msg) {
  view.holdReplies.push(msg);
  const reply = $('hold-reply');
  if (msg.type === 'hold' && msg.accepted) {
    reply.textContent = 'hold sent';
    reply.className = 'reply warn';
  } else {
    reply.textContent = msg.code === 'bad_token' ? 'wrong token' : `refused: ${msg.code}`;
    reply.className = 'reply warn';
  }
}

$('hold-form').addEventListener('submit', (event) => {
  event.preventDefault();
  const token = $('token').value;
  if (!token) { $('hold-reply').textContent = 'enter the token first'; return; }
  if (!live || live.readyState !== WebSocket.OPEN) { $('hold-reply').textContent = 'not connected'; return; }
  live.send(JSON.stringify({ type: 'hold', token }));
});
$('token').addEventListener('input', showPairing);
$('pair-host').addEventListener('input', () => { view.pairUrl = ''; showPairing(); });

fetch('/machine.json')
  .then((r) => r.json())
  .then((machine) => {
    view.machine = machine;
    drawMachine(machine);
    if (view.last) { shownState = null; showMachine(view.last); }
  })
  .catch((e) => { $('status-line').textContent = `cannot load the state diagram: ${e}`; });
connect();
