// wristlinkd browser watch: a phone's (or watch's) motion sensors -> the watch
// protocol, version 1 (watch-protocol.md), over a WebSocket to the page's own
// origin (/v1/watch on the same listener, so one TLS certificate serves both).
//
// Sensors (W3C "Device Orientation and Motion"):
//   devicemotion: accelerationIncludingGravity -> acc (m/s2, gravity included:
//     face up reads (0, 0, +9.8), the protocol's sign), acceleration -> lin
//     (m/s2), rotationRate -> gyro. rotationRate is in deg/s and, as the spec
//     says ("alpha (x axis), beta (y axis), gamma (z axis)", the text since
//     w3c/deviceorientation#43, matching Chrome, Firefox and Safari), alpha is
//     the rate about the device x axis, beta about y, gamma about z.
//   orientation: RelativeOrientationSensor's quaternion [x, y, z, w] where the
//     Generic Sensor API exists (Chromium), else deviceorientation's intrinsic
//     Z-X'-Y'' Euler angles (alpha, beta, gamma in degrees), both turned into
//     the protocol's [w, x, y, z] device -> earth quaternion.
// The W3C device frame is the protocol's watch frame (x right, y up the
// screen, z out of it), so no axis is swapped.
//
// Options in the URL fragment (never sent to the server):
//   #token=T          the pairing token (stored on this device, then removed
//                     from the address bar)
//   &role=observer    ask to watch instead of fly
//   &id=NAME          the watch_id (default: a random one kept on this device)
//   &orientation=events   use deviceorientation even where the sensor API exists
//   &flash=1          flash the screen even where the device can vibrate
'use strict';

(function () {
  const DEG = Math.PI / 180;
  const FLUSH_MS = 40; // a batch every 40 ms: 25 messages/s, at most 40 ms added latency
  const MAX_QUEUE = 64;
  const ACC_LIMIT_M_S2 = 159.9; // watch-protocol.md 4.2 ranges
  const GYRO_LIMIT_RAD_S = 39.9;
  const GESTURE_SHOWN_MS = 2500;
  const GLYPHS = { up: '↑', down: '↓', left: '←', right: '→', circle: '⟳' };
  // Guided sessions (watch-protocol.md 4.8): `wristlinkd record` and `enrol`
  // prompt with state messages; the prompt's text is the headline then.
  const GUIDED = { recording: 'recording', enrolling: 'enrolment' };
  const GUIDED_PHASES = {
    waiting: 'waiting for motion', ready: 'get ready', go: 'go', rest: 'rest',
    adapting: 'adapting the model', recognised: 'check: recognised',
    missed: 'check: missed', done: 'done',
  };

  // -- pure helpers (also used by the browser tests) --------------------------

  function quatMul(a, b) {
    const [aw, ax, ay, az] = a;
    const [bw, bx, by, bz] = b;
    return [
      aw * bw - ax * bx - ay * by - az * bz,
      aw * bx + ax * bw + ay * bz - az * by,
      aw * by - ax * bz + ay * bw + az * bx,
      aw * bz + ax * by - ay * bx + az * bw,
    ];
  }

  // deviceorientation's angles (degrees) -> [w, x, y, z], device -> earth.
  // The spec rotates the device frame about z by alpha, then about the new x
  // by beta, then about the new y by gamma: q = qz(alpha) qx(beta) qy(gamma).
  function quaternionFromEuler(alphaDeg, betaDeg, gammaDeg) {
    const h = (deg) => (deg * DEG) / 2;
    const qz = [Math.cos(h(alphaDeg)), 0, 0, Math.sin(h(alphaDeg))];
    const qx = [Math.cos(h(betaDeg)), Math.sin(h(betaDeg)), 0, 0];
    const qy = [Math.cos(h(gammaDeg)), 0, Math.sin(h(gammaDeg)), 0];
    return quatMul(quatMul(qz, qx), qy);
  }

  // The Generic Sensor API's [x, y, z, w] -> the protocol's [w, x, y, z].
  function quaternionFromSensor(q) {
    return [q[3], q[0], q[1], q[2]];
  }

  const clamp = (v, limit) => Math.max(-limit, Math.min(limit, v));
  const round = (v, digits) => Number(v.toFixed(digits));
  const finite = (...vs) => vs.every((v) => typeof v === 'number' && Number.isFinite(v));

  // One devicemotion event -> one protocol sample (without t_ms), or null.
  function motionSample(event, quat) {
    const g = event.accelerationIncludingGravity;
    if (!g || !finite(g.x, g.y, g.z)) return null;
    const sample = { acc: [g.x, g.y, g.z].map((v) => round(clamp(v, ACC_LIMIT_M_S2), 4)) };
    const r = event.rotationRate;
    if (r && finite(r.alpha, r.beta, r.gamma)) {
      // alpha = x, beta = y, gamma = z (see the top of this file); deg/s -> rad/s.
      sample.gyro = [r.alpha, r.beta, r.gamma].map((v) => round(clamp(v * DEG, GYRO_LIMIT_RAD_S), 5));
    }
    const a = event.acceleration;
    if (a && finite(a.x, a.y, a.z)) {
      sample.lin = [a.x, a.y, a.z].map((v) => round(clamp(v, ACC_LIMIT_M_S2), 4));
    }
    if (quat) sample.quat = quat.map((v) => round(v, 6));
    return sample;
  }

  // A haptic message -> a navigator.vibrate() pattern (ms: on, off, on, ...).
  // Browsers have no amplitude control, so the level becomes the duty cycle of
  // the pulse train (watch-protocol.md 10): 25 % on at level 0, 75 % at level
  // 1; the alarm is the strongest pattern. Never longer than ttl_s (the watch
  // stops by itself). phaseMs continues a running pulse train without a jolt
  // when a continuous cue is refreshed.
  function vibrationPattern(cue, phaseMs = 0) {
    if (!cue || cue.kind === 'stop') return [];
    const total = Math.min(cue.duration_s, cue.ttl_s) * 1000;
    if (!(total > 0)) return [];
    if (cue.kind === 'ack' || !(cue.pulse_hz > 0)) return [Math.round(Math.max(total, 30))];
    const period = 1000 / cue.pulse_hz;
    const level = Math.max(0, Math.min(1, cue.level));
    const duty = cue.kind === 'alarm' ? 0.75 : 0.25 + 0.5 * level;
    const on = Math.max(20, period * duty);
    const off = Math.max(20, period - on);
    const pattern = [];
    let left = total;
    let phase = ((phaseMs % period) + period) % period;
    if (phase >= on) {
      const rest = Math.min(left, period - phase);
      pattern.push(0, Math.round(rest));
      left -= rest;
      phase = 0;
    }
    while (left >= 10) {
      const v = Math.min(left, on - phase);
      pattern.push(Math.round(v));
      left -= v;
      phase = 0;
      if (left < 10) break;
      const p = Math.min(left, off);
      pattern.push(Math.round(p));
      left -= p;
    }
    return pattern;
  }

  // -- page state ------------------------------------------------------------

  const $ = (id) => document.getElementById(id);
  const options = new URLSearchParams(location.hash.slice(1));
  const stats = { sent: 0, messages: 0, motionEvents: 0, rejected: {}, vibrations: 0, flashes: 0 };
  const ui = {
    state: null, phase: '', gesture: null, accepted: null, message: '',
    role: null, link: 'off', haptic: null,
  };
  let ws = null;
  let welcomed = false;
  let seq = 0;
  let queue = [];
  let lastT = -Infinity;
  let quat = null;
  let quatSource = 'none';
  let maxBatch = 64;
  let retryMs = 1000;
  let reconnect = true;
  let started = false;
  let sensing = false;
  let wakeLock = null;
  let haptic = null; // {kind, pulse_hz, start, until, ttlTimer, flashTimers}
  let gestureTimer = null;
  let rateCount = 0;

  function storageGet(key) {
    try { return localStorage.getItem(key); } catch (_) { return null; }
  }
  function storageSet(key, value) {
    try { localStorage.setItem(key, value); } catch (_) { /* private mode */ }
  }

  function readToken() {
    const fromUrl = options.get('token');
    if (fromUrl) {
      storageSet('wristlinkd.token', fromUrl);
      options.delete('token');
      const rest = options.toString();
      // Take the token out of the address bar (and out of screenshots).
      history.replaceState(null, '', location.pathname + location.search + (rest ? '#' + rest : ''));
      return fromUrl;
    }
    return storageGet('wristlinkd.token') || '';
  }

  function watchId() {
    const wanted = options.get('id');
    if (wanted && /^[A-Za-z0-9._:@-]{1,64}$/.test(wanted)) return wanted;
    let id = storageGet('wristlinkd.watch_id');
    if (!id) {
      const bytes = new Uint8Array(4);
      crypto.getRandomValues(bytes);
      id = 'browser-' + Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
      storageSet('wristlinkd.watch_id', id);
    }
    return id;
  }

  function deviceName() {
    const ua = navigator.userAgent || 'browser';
    const m = ua.match(/\(([^)]*)\)/);
    return ('browser ' + (m ? m[1] : ua)).replace(/[^\x20-\x7e]/g, '').slice(0, 64);
  }

  let token = readToken();
  const id = watchId();
  const role = options.get('role') === 'observer' ? 'observer' : 'pilot';
  const canVibrate = typeof navigator.vibrate === 'function';
  const flashAlways = options.get('flash') === '1';

  // -- rendering -------------------------------------------------------------

  function setLink(kind, text) {
    ui.link = kind;
    const el = $('link');
    el.className = 'pill ' + kind;
    el.textContent = text;
  }

  function problem(text) {
    const el = $('problem');
    el.hidden = !text;
    el.textContent = text || '';
  }

  // A guided session's prompt: its text large ("UP (1/18)", "UP NOW",
  // "missed DOWN (saw UP)"), the session and phase above the gesture's glyph,
  // coloured by phase (go: blue, recognised: green, missed: red). A check
  // result stays in the small line under the next prompts (and "done") until
  // the next "go".
  let guidedResult = null;
  function showGuided(msg) {
    const result = msg.phase === 'recognised' || msg.phase === 'missed';
    if (result) guidedResult = msg;
    else if (msg.phase === 'go' || msg.phase === 'waiting') guidedResult = null;
    const text = msg.message || msg.phase;
    const el = $('state');
    el.textContent = text;
    el.className = 'state' + (text.length > 12 ? ' long' : '');
    $('phase').textContent = GUIDED[msg.state] + ' · ' + (GUIDED_PHASES[msg.phase] || msg.phase);
    const note = guidedResult && !result ? guidedResult : null;
    $('message').textContent = note ? note.message : '';
    $('message').className = 'message' + (note ? ' ' + note.phase : '');
    clearTimeout(gestureTimer);
    const mark = msg.phase === 'missed' ? ' ✗' : msg.phase === 'recognised' ? ' ✓' : '';
    const g = $('gesture');
    g.textContent = msg.gesture ? (GLYPHS[msg.gesture] || msg.gesture.toUpperCase()) + mark : '';
    g.className = 'gesture';
    $('face').className = 'guided ' + msg.phase;
  }

  function showState(msg) {
    ui.state = msg.state;
    ui.phase = msg.phase;
    ui.message = msg.message || '';
    if (GUIDED[msg.state]) {
      ui.gesture = msg.gesture;
      ui.accepted = msg.accepted;
      showGuided(msg);
      return;
    }
    $('face').className = '';
    $('state').className = 'state';
    $('message').className = 'message';
    $('state').textContent = msg.state.replace(/_/g, ' ');
    $('phase').textContent = msg.phase && msg.phase !== 'idle' ? msg.phase.replace(/_/g, ' ') : '';
    $('message').textContent = ui.message;
    if (msg.gesture) {
      ui.gesture = msg.gesture;
      ui.accepted = msg.accepted;
      const el = $('gesture');
      el.textContent = (GLYPHS[msg.gesture] || '') + ' ' + msg.gesture.toUpperCase() + (msg.accepted ? '' : ' ✗');
      el.className = 'gesture ' + (msg.accepted ? 'accepted' : 'refused');
      clearTimeout(gestureTimer);
      gestureTimer = setTimeout(() => { el.textContent = ''; el.className = 'gesture'; }, GESTURE_SHOWN_MS);
    }
  }

  function flash(pattern, cue) {
    const el = $('flash');
    for (const t of haptic && haptic.flashTimers ? haptic.flashTimers : []) clearTimeout(t);
    const timers = [];
    el.className = cue ? cue.kind : '';
    el.style.setProperty('--flash-opacity', String(0.35 + 0.55 * Math.max(0, Math.min(1, cue ? cue.level : 0))));
    let t = 0;
    pattern.forEach((ms, i) => {
      const on = i % 2 === 0;
      if (ms > 0) timers.push(setTimeout(() => el.classList.toggle('on', on), t));
      t += ms;
    });
    timers.push(setTimeout(() => el.classList.remove('on'), t));
    if (pattern.length) stats.flashes += 1;
    return timers;
  }

  function stopHaptic() {
    if (canVibrate) navigator.vibrate(0);
    if (haptic) {
      clearTimeout(haptic.ttlTimer);
      for (const t of haptic.flashTimers) clearTimeout(t);
    }
    $('flash').classList.remove('on');
    haptic = null;
    ui.haptic = null;
    $('level').style.width = '0';
    $('haptic-kind').textContent = 'no vibration';
  }

  function renderHaptic(cue) {
    if (cue.kind === 'stop') { stopHaptic(); return; }
    const now = performance.now();
    const same = haptic && haptic.kind === cue.kind && Math.abs(haptic.pulse_hz - cue.pulse_hz) < 0.05 && now < haptic.until;
    const start = same ? haptic.start : now;
    const pattern = vibrationPattern(cue, cue.pulse_hz > 0 ? now - start : 0);
    if (haptic) clearTimeout(haptic.ttlTimer);
    if (canVibrate) {
      navigator.vibrate(pattern.length ? pattern : 0);
      stats.vibrations += 1;
    }
    const flashTimers = !canVibrate || flashAlways ? flash(pattern, cue) : [];
    const total = pattern.reduce((a, b) => a + b, 0);
    haptic = {
      kind: cue.kind, pulse_hz: cue.pulse_hz, start, until: now + total, flashTimers,
      ttlTimer: setTimeout(stopHaptic, cue.ttl_s * 1000),
    };
    ui.haptic = {
      kind: cue.kind, level: cue.level, pulse_hz: cue.pulse_hz,
      duration_s: cue.duration_s, ttl_s: cue.ttl_s, pattern,
    };
    $('level').style.width = Math.round(100 * Math.max(0, Math.min(1, cue.level))) + '%';
    $('level').className = cue.kind;
    $('haptic-kind').textContent = cue.kind + (cue.pulse_hz > 0 ? ' ' + cue.pulse_hz.toFixed(1) + ' Hz' : '');
  }

  // -- the link ----------------------------------------------------------------

  let linkProblem = false;

  function connect() {
    const scheme = location.protocol === 'https:' ? 'wss:' : 'ws:';
    welcomed = false;
    setLink('warn', 'connecting…');
    ws = new WebSocket(scheme + '//' + location.host + '/v1/watch');
    let opened = false;
    ws.onopen = () => {
      opened = true;
      ws.send(JSON.stringify({
        type: 'hello', protocol: 1, watch_id: id, token, role,
        device: deviceName(), rate_hz: 60, haptics: canVibrate,
      }));
    };
    ws.onmessage = (event) => {
      let msg;
      try { msg = JSON.parse(event.data); } catch (_) { return; }
      onMessage(msg);
    };
    ws.onclose = () => {
      welcomed = false;
      ws = null;
      stopHaptic();
      if (!opened && location.protocol === 'https:') {
        // iOS Safari opens an https page past its warning but refuses wss://
        // to a certificate it does not trust (watch-protocol.md 8.4).
        linkProblem = true;
        problem('Cannot open the secure link. If the daemon uses its own certificate, '
          + 'install and trust ' + location.origin + '/wristlinkd.crt first (iPhone: then '
          + 'Settings > General > About > Certificate Trust Settings).');
      }
      if (!reconnect) return;
      setLink('bad', 'reconnecting…');
      setTimeout(connect, retryMs);
      retryMs = Math.min(8000, retryMs * 2);
    };
  }

  function onMessage(msg) {
    switch (msg.type) {
      case 'welcome':
        welcomed = true;
        if (linkProblem) { linkProblem = false; problem(''); }
        retryMs = 1000;
        seq = 0;
        lastT = -Infinity;
        maxBatch = msg.max_batch_samples || 64;
        ui.role = msg.role;
        $('role').textContent = msg.role + (msg.message ? ': ' + msg.message : '');
        setLink('ok', msg.role === 'pilot' ? 'connected · pilot' : 'connected · observer');
        problem('');
        break;
      case 'state':
        showState(msg);
        break;
      case 'haptic':
        renderHaptic(msg);
        break;
      case 'error':
        stats.rejected[msg.code] = (stats.rejected[msg.code] || 0) + 1;
        if (msg.code === 'bad_token') {
          reconnect = false;
          problem('Wrong pairing token: enter the daemon\'s [watch] token.');
          $('token-row').hidden = false;
          $('setup').hidden = false;
          started = false;
          setLink('bad', 'refused');
        } else if (msg.code === 'pilot_taken' || msg.code === 'busy') {
          reconnect = false;
          problem(msg.message || msg.code);
          setLink('bad', 'refused');
        }
        break;
      case 'bye':
        stopHaptic();
        if (msg.reason === 'replaced') {
          reconnect = false;
          setLink('off', 'replaced by another connection');
        } else if (msg.reason === 'timed out' && !stats.sent) {
          // The daemon freed the pilot role: no samples ever reached it (no
          // motion sensors). Redialling would take the role back from a
          // watch that can fly; a page whose sensors paused redials.
          reconnect = false;
          started = false;
          setLink('off', 'no motion samples: pilot role released');
          problem('No motion samples reached the daemon. Tap Start to try again.');
          $('setup').hidden = false;
        }
        break;
      default:
        break;
    }
  }

  function send(message) {
    ws.send(JSON.stringify(message));
    stats.messages += 1;
  }

  function flush() {
    if (!queue.length) return;
    if (!ws || !welcomed || ws.readyState !== WebSocket.OPEN || ws.bufferedAmount > 65536) {
      if (queue.length > MAX_QUEUE) queue = queue.slice(-MAX_QUEUE);
      return;
    }
    const samples = queue;
    queue = [];
    for (let i = 0; i < samples.length; i += maxBatch) {
      const chunk = samples.slice(i, i + maxBatch);
      seq = (seq + 1) % 4294967296;
      if (chunk.length === 1) send({ type: 'imu', seq, ...chunk[0] });
      else send({ type: 'batch', seq, samples: chunk });
      stats.sent += chunk.length;
    }
    $('sent').textContent = stats.sent + ' sent';
  }

  // -- sensors -----------------------------------------------------------------

  let lastSampleAt = 0;
  let revivedAt = 0;

  function onMotion(event) {
    stats.motionEvents += 1;
    rateCount += 1;
    const sample = motionSample(event, quat);
    if (!sample) return;
    lastSampleAt = performance.now();
    // t_ms must increase strictly within a message (watch-protocol.md 4.3).
    let t = round(event.timeStamp, 3);
    if (t <= lastT) t = round(lastT + 0.01, 3);
    lastT = t;
    queue.push({ t_ms: t, ...sample });
  }

  function onOrientation(event) {
    if (finite(event.alpha, event.beta, event.gamma)) {
      quat = quaternionFromEuler(event.alpha, event.beta, event.gamma);
    }
  }

  function useOrientationEvents() {
    quatSource = 'deviceorientation';
    window.addEventListener('deviceorientation', onOrientation);
    $('source').textContent = 'DeviceMotion + deviceorientation';
  }

  function startOrientation() {
    if (options.get('orientation') !== 'events' && typeof window.RelativeOrientationSensor === 'function') {
      try {
        const sensor = new RelativeOrientationSensor({ frequency: 60, referenceFrame: 'device' });
        sensor.addEventListener('reading', () => {
          if (sensor.quaternion) quat = quaternionFromSensor(sensor.quaternion);
        });
        sensor.addEventListener('error', (e) => {
          // Not allowed or not readable: deviceorientation is the fallback.
          if (quatSource === 'sensor') { quat = null; useOrientationEvents(); }
          console.warn('orientation sensor: ' + (e.error ? e.error.name : 'error'));
        });
        sensor.start();
        quatSource = 'sensor';
        $('source').textContent = 'DeviceMotion + RelativeOrientationSensor';
        return;
      } catch (e) {
        console.warn('orientation sensor unavailable: ' + e);
      }
    }
    useOrientationEvents();
  }

  async function keepAwake() {
    if (!('wakeLock' in navigator)) { $('awake').textContent = 'screen may sleep'; return; }
    try {
      wakeLock = await navigator.wakeLock.request('screen');
      $('awake').textContent = 'screen kept on';
      wakeLock.addEventListener('release', () => { $('awake').textContent = 'screen may sleep'; });
    } catch (e) {
      $('awake').textContent = 'screen may sleep';
    }
  }

  async function start() {
    if (started) return;
    const typed = $('token').value.trim();
    if (typed) { token = typed; storageSet('wristlinkd.token', typed); }
    if (!token) {
      $('token-row').hidden = false;
      problem('Enter the pairing token (or open the link from the dashboard\'s QR code).');
      return;
    }
    if (!window.isSecureContext) {
      problem('Motion sensors need a secure page: open it over https:// (set [watch] tls_cert_file and tls_key_file).');
      return;
    }
    // iOS asks only from a tap: call requestPermission before any await.
    const asks = [];
    if (typeof DeviceMotionEvent !== 'undefined' && typeof DeviceMotionEvent.requestPermission === 'function') {
      asks.push(DeviceMotionEvent.requestPermission());
    }
    if (typeof DeviceOrientationEvent !== 'undefined' && typeof DeviceOrientationEvent.requestPermission === 'function') {
      asks.push(DeviceOrientationEvent.requestPermission());
    }
    const answers = await Promise.all(asks.map((p) => p.catch(() => 'denied')));
    if (answers.some((a) => a !== 'granted')) {
      problem('Motion access was refused. Allow "Motion & Orientation Access" and reload.');
      return;
    }
    started = true;
    reconnect = true;
    problem('');
    $('setup').hidden = true;
    if (!sensing) {
      sensing = true;
      window.addEventListener('devicemotion', onMotion);
      startOrientation();
    }
    keepAwake();
    connect();
    setTimeout(() => {
      if (!stats.motionEvents) problem('No motion events: this device may have no motion sensors.');
    }, 2000);
  }

  document.addEventListener('visibilitychange', () => {
    if (document.visibilityState === 'visible' && started && wakeLock && wakeLock.released) keepAwake();
  });
  // A motion source that fell silent (a sensor error stops the browser's
  // pump): nothing is sent, so the daemon holds; listen afresh to revive it.
  function reviveMotion() {
    const now = performance.now();
    if (!started || now - lastSampleAt < 1000 || now - revivedAt < 2000) return;
    revivedAt = now;
    window.removeEventListener('devicemotion', onMotion);
    window.addEventListener('devicemotion', onMotion);
  }

  setInterval(flush, FLUSH_MS);
  setInterval(reviveMotion, 500);
  setInterval(() => { $('rate').textContent = rateCount + ' Hz'; rateCount = 0; }, 1000);

  $('start').addEventListener('click', start);
  if (!token) $('token-row').hidden = false;
  if (!canVibrate) $('haptic-kind').textContent = 'no vibration here: the screen flashes';

  window.wristlinkWatch = {
    quaternionFromEuler, quaternionFromSensor, motionSample, vibrationPattern,
    stats, ui, id, role,
    get quatSource() { return quatSource; },
    get connected() { return welcomed; },
  };
})();
