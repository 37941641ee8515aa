// The lanechange live view: draws the frames bridge/view.py pushes (live, over /view/ws) or a
// recorded trace (replay, from /view/replay.json). Read-only: the page never sends anything
// that could drive the car. Plain JavaScript and a canvas; no library, no build step.
(function () {
  'use strict';

  var CAR_LENGTH_M = 4.47;
  var CAR_WIDTH_M = 2.43;
  var PX_PER_M = 8.0;  // the canvas shows 59 m ahead and 30 m behind, as the DQN's grid
  var SAFETY_SHOWN_S = 3.0;  // a safety prediction stays drawn this long (sim time)
  var ACTIONS = ['KEEP', 'LEFT', 'RIGHT'];

  // Everything the page knows; tests read it (window.lanechangeView).
  var state = {
    mode: null, connected: false, track: null, frame: null, framesReceived: 0,
    reconnects: 0, replay: null, replayTime: 0, playing: false
  };
  window.lanechangeView = state;

  function $(id) { return document.getElementById(id); }
  function num(v, digits) { return (v === null || v === undefined) ? '–' : Number(v).toFixed(digits); }
  function text(el, value) { el.textContent = value; }
  function cell(row, value, cls) {
    var td = document.createElement('td');
    td.textContent = value;
    if (cls) { td.className = cls; }
    row.appendChild(td);
    return td;
  }

  // ---- the bird's-eye view ---------------------------------------------------------------
  function Camera(canvas, ego) {
    this.cx = canvas.width / 2;
    this.cy = canvas.height * 0.66;
    this.x = ego.x; this.y = ego.y;
    this.cos = Math.cos(ego.yaw_rad); this.sin = Math.sin(ego.yaw_rad);
    this.range = Math.hypot(canvas.width, canvas.height) / PX_PER_M;
  }
  // The ego's heading points up; its left (map frame, counter-clockwise) is the screen's left.
  Camera.prototype.point = function (x, y) {
    var dx = x - this.x, dy = y - this.y;
    var along = dx * this.cos + dy * this.sin;
    var left = -dx * this.sin + dy * this.cos;
    return [this.cx - left * PX_PER_M, this.cy - along * PX_PER_M];
  };
  Camera.prototype.near = function (x, y) {
    var dx = x - this.x, dy = y - this.y;
    return dx * dx + dy * dy < this.range * this.range;
  };
  Camera.prototype.angle = function (heading) {  // canvas rotation of a map heading
    return -(heading - Math.atan2(this.sin, this.cos));
  };

  function drawPolyline(ctx, cam, points) {
    ctx.beginPath();
    for (var i = 0; i < points.length; i++) {
      var p = cam.point(points[i][0], points[i][1]);
      if (i === 0) { ctx.moveTo(p[0], p[1]); } else { ctx.lineTo(p[0], p[1]); }
    }
    ctx.stroke();
  }

  function drawLaneLines(ctx, cam) {
    if (!state.track) { return; }
    state.track.lines.forEach(function (line) {
      var d = line.d_m, n = line.x.length;
      ctx.strokeStyle = d === 0 ? '#fdd835' : '#eeeeee';
      ctx.lineWidth = d === 0 || d >= 12 ? 2 : 1.5;
      ctx.setLineDash(d === 0 || d >= 12 ? [] : [3 * PX_PER_M, 6 * PX_PER_M]);
      ctx.beginPath();
      var drawing = false;
      for (var k = 0; k <= n; k++) {
        var i = k % n;  // closed loop: join the last point to the first
        if (!cam.near(line.x[i], line.y[i])) { drawing = false; continue; }
        var p = cam.point(line.x[i], line.y[i]);
        if (drawing) { ctx.lineTo(p[0], p[1]); } else { ctx.moveTo(p[0], p[1]); drawing = true; }
      }
      ctx.stroke();
    });
    ctx.setLineDash([]);
  }

  function drawCar(ctx, cam, x, y, heading, fill, label) {
    var p = cam.point(x, y);
    ctx.save();
    ctx.translate(p[0], p[1]);
    ctx.rotate(cam.angle(heading));
    ctx.fillStyle = fill;
    ctx.strokeStyle = '#111';
    ctx.lineWidth = 1;
    // Long side along the heading, which points up on the screen for angle 0.
    ctx.fillRect(-CAR_WIDTH_M * PX_PER_M / 2, -CAR_LENGTH_M * PX_PER_M / 2,
      CAR_WIDTH_M * PX_PER_M, CAR_LENGTH_M * PX_PER_M);
    ctx.strokeRect(-CAR_WIDTH_M * PX_PER_M / 2, -CAR_LENGTH_M * PX_PER_M / 2,
      CAR_WIDTH_M * PX_PER_M, CAR_LENGTH_M * PX_PER_M);
    ctx.restore();
    if (label !== null) {
      ctx.fillStyle = '#fff';
      ctx.font = '10px sans-serif';
      ctx.fillText(label, p[0] + CAR_WIDTH_M * PX_PER_M / 2 + 2, p[1] + 3);
    }
  }

  function drawSafety(ctx, cam, frame) {
    var s = frame.safety;
    if (!s || frame.t_s - s.t_s > SAFETY_SHOWN_S || frame.t_s < s.t_s) { return; }
    ctx.lineWidth = 2;
    ctx.setLineDash([4, 4]);
    s.cars.forEach(function (car) {
      ctx.strokeStyle = car.id === s.closest_car && !s.safe ? '#e53935' : '#ffb300';
      drawPolyline(ctx, cam, car.points);
    });
    ctx.strokeStyle = s.safe ? '#ffb300' : '#e53935';
    ctx.lineWidth = 3;
    drawPolyline(ctx, cam, s.ego);
    ctx.setLineDash([]);
  }

  function drawRoad(frame) {
    var canvas = $('road');
    var ctx = canvas.getContext('2d');
    ctx.fillStyle = '#3a3f44';
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!frame) { return; }
    var cam = new Camera(canvas, frame.ego);
    drawLaneLines(ctx, cam);
    ctx.fillStyle = '#616161';
    (frame.consumed || []).forEach(function (pt) {
      var p = cam.point(pt[0], pt[1]);
      ctx.fillRect(p[0] - 1.5, p[1] - 1.5, 3, 3);
    });
    if (frame.path && frame.path.length) {
      ctx.strokeStyle = '#29b6f6';
      ctx.lineWidth = 2;
      drawPolyline(ctx, cam, frame.path);
    }
    drawSafety(ctx, cam, frame);
    frame.cars.forEach(function (c) { drawCar(ctx, cam, c[1], c[2], c[3], '#90a4ae', String(c[0])); });
    drawCar(ctx, cam, frame.ego.x, frame.ego.y, frame.ego.yaw_rad, '#4caf50', null);
    ctx.fillStyle = '#ddd';
    ctx.font = '12px sans-serif';
    ctx.fillText('lane ' + frame.ego.lane + '  ' + num(frame.ego.speed_mps, 1) + ' m/s  s = ' +
      num(frame.ego.s_m, 0) + ' m', 8, 16);
    ctx.fillText('10 m', 8, canvas.height - 12);
    ctx.fillRect(40, canvas.height - 16, 10 * PX_PER_M, 3);
  }

  // ---- the panels ------------------------------------------------------------------------
  function qText(q) {
    return q ? q.map(function (v) { return num(v, 2); }).join(' / ') : '–';
  }

  function drawDecisions(frame) {
    var body = $('decisions').tBodies[0];
    body.textContent = '';
    var decisions = frame.decisions || [];
    if (!decisions.length) {
      var empty = document.createElement('tr');
      var td = cell(empty, frame.source === 'trace' ?
        'decisions are made by the server; a simulator trace does not hold them' :
        'no decision yet');
      td.colSpan = 6;
      td.className = 'why';
      body.appendChild(empty);
    }
    decisions.forEach(function (d) {
      var row = document.createElement('tr');
      row.className = 'decision' + (d.vetoed ? ' vetoed' : '') + (d.taken !== 'KEEP' ? ' changed' : '');
      cell(row, num(d.t_s, 2));
      cell(row, String(d.lane));
      cell(row, d.asked);
      cell(row, d.taken, 'taken');
      cell(row, d.vetoed ? 'vetoed: ' + d.reason : (d.illegal ? d.reason : (d.reason || '')), 'why');
      cell(row, qText(d.q), 'q');
      body.appendChild(row);
    });
    var s = frame.safety, el = $('safety');
    if (s) {
      el.className = 'note' + (s.safe ? '' : ' bad');
      text(el, 'safety check t=' + num(s.t_s, 2) + ' s toward lane ' + s.target_lane + ': ' +
        (s.safe ? 'safe (closest ' + num(s.min_distance_m, 1) + ' m, threshold ' +
          num(s.threshold_m, 1) + ' m)' : 'unsafe: ' + s.reason));
    }
  }

  function drawQ(frame) {
    var box = $('q-values');
    var q = frame.q;
    if (frame.source === 'trace') {
      box.innerHTML = '<p class="note">Q-values are the server\'s: a simulator trace does not hold them</p>';
      return;
    }
    if (!q || !q.q) {
      if ((frame.decisions || []).length) {  // decisions but no Q-values: not a DQN policy
        box.innerHTML = '<p class="note">this policy publishes no Q-values</p>';
      }
      return;
    }
    box.textContent = '';
    var finite = q.q.filter(function (v) { return v !== null; });
    var lo = Math.min.apply(null, finite.concat([0])), hi = Math.max.apply(null, finite.concat([0]));
    var span = (hi - lo) || 1;
    q.q.forEach(function (v, i) {
      var row = document.createElement('div');
      row.className = 'q-row' + (ACTIONS[i] === q.action ? ' best' : '');
      var name = document.createElement('span');
      name.textContent = ACTIONS[i];
      var bar = document.createElement('div');
      bar.className = 'bar';
      var fill = document.createElement('div');
      fill.className = 'fill';
      fill.style.width = (v === null ? 0 : 100 * (v - lo) / span) + '%';
      bar.appendChild(fill);
      var value = document.createElement('span');
      value.className = 'q-value';
      value.textContent = num(v, 3);
      row.appendChild(name); row.appendChild(bar); row.appendChild(value);
      box.appendChild(row);
    });
  }

  function drawGrid(frame) {
    var canvas = $('grid'), ctx = canvas.getContext('2d');
    var grid = frame.q && frame.q.grid;
    ctx.fillStyle = '#2c333a';
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!grid) { return; }
    var w = canvas.width / 3, h = canvas.height / grid.length;
    for (var r = 0; r < grid.length; r++) {
      for (var c = 0; c < 3; c++) {
        var v = grid[r][c];
        // Empty cells hold 1, the ego its speed (> 0), other cars minus theirs.
        ctx.fillStyle = v >= 1 ? '#eceff1' : (v > 0 ? 'rgb(40,' + Math.round(120 + 250 * v) + ',60)' :
          'rgb(' + Math.round(150 - 250 * v) + ',40,40)');
        ctx.fillRect(c * w + 1, r * h + 0.5, w - 2, h - 1);
      }
    }
  }

  function bar(label, value, limit, unit) {
    var wrap = document.createElement('div');
    var head = document.createElement('div');
    head.className = 'bar-label';
    var a = document.createElement('span'), b = document.createElement('span');
    a.textContent = label;
    b.textContent = num(value, 2) + ' / ' + num(limit, 2) + ' ' + unit;
    head.appendChild(a); head.appendChild(b);
    var track = document.createElement('div');
    track.className = 'bar';
    var fill = document.createElement('div');
    var full = limit * 1.25;
    var magnitude = value === null ? 0 : Math.abs(value);
    fill.className = 'fill' + (magnitude >= limit ? ' over' : '');
    fill.style.width = Math.min(100, 100 * magnitude / full) + '%';
    var mark = document.createElement('div');
    mark.className = 'limit';
    mark.style.left = (100 / 1.25) + '%';
    track.appendChild(fill); track.appendChild(mark);
    wrap.appendChild(head); wrap.appendChild(track);
    return wrap;
  }

  function drawMotion(frame) {
    var m = frame.monitor, box = $('motion'), lim = m.limits;
    box.textContent = '';
    box.appendChild(bar('speed', m.speed_mps, lim.speed_mps, 'm/s'));
    box.appendChild(bar('acceleration (total)', m.accel_mps2, lim.accel_mps2, 'm/s²'));
    box.appendChild(bar('jerk', m.jerk_mps3, lim.jerk_mps3, 'm/s³'));
  }

  var COUNTER_NAMES = {
    frames: 'frames', ticks: 'physics ticks', decisions: 'decisions', lane_changes: 'lane changes',
    vetoes: 'vetoes', aborts: 'aborts', incidents_seen: 'incidents seen',
    latency_ms: 'latency (ms)', latency_p99_ms: 'latency p99 (ms)'
  };

  function drawCounters(frame) {
    var body = $('counters').tBodies[0];
    body.textContent = '';
    var rows = [];
    Object.keys(frame.counters).forEach(function (k) {
      var v = frame.counters[k];
      if (v === null || v === undefined) { return; }
      rows.push([COUNTER_NAMES[k] || k, typeof v === 'number' && v % 1 ? v.toFixed(3) : String(v), k]);
    });
    Object.keys(frame.incidents || {}).forEach(function (k) {
      rows.push(['  ' + k.replace(/_/g, ' '), String(frame.incidents[k]), 'incident-' + k]);
    });
    rows.forEach(function (r) {
      var row = document.createElement('tr');
      row.dataset.counter = r[2];
      cell(row, r[0]); cell(row, r[1]);
      body.appendChild(row);
    });
  }

  function render(frame) {
    state.frame = frame;
    text($('clock'), 't = ' + num(frame.t_s, 2) + ' s');
    drawRoad(frame);
    drawDecisions(frame);
    drawQ(frame);
    drawGrid(frame);
    drawMotion(frame);
    drawCounters(frame);
  }

  function setStatus(label, cls) {
    var el = $('status');
    el.textContent = label;
    el.className = 'status ' + (cls || '');
  }

  // ---- live ------------------------------------------------------------------------------
  var retryMs = 250;

  function connect() {
    var url = (location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/view/ws';
    var ws = new WebSocket(url);
    ws.onopen = function () {
      state.connected = true;
      retryMs = 250;
      setStatus('live: connected', 'ok');
    };
    ws.onmessage = function (event) {
      var msg = JSON.parse(event.data);
      if (msg.type === 'track') {
        state.track = msg;
      } else if (msg.type === 'frame') {
        state.framesReceived += 1;
        render(msg);
      }
    };
    ws.onclose = function () {
      if (state.connected) { state.reconnects += 1; }
      state.connected = false;
      setStatus('disconnected: reconnecting…', 'bad');
      setTimeout(connect, retryMs);
      retryMs = Math.min(2000, retryMs * 2);
    };
  }

  // ---- replay ----------------------------------------------------------------------------
  function frameAt(t) {
    var frames = state.replay.frames, lo = 0, hi = frames.length - 1;
    while (lo < hi) {  // the last frame at or before t
      var mid = (lo + hi + 1) >> 1;
      if (frames[mid].t_s <= t) { lo = mid; } else { hi = mid - 1; }
    }
    return frames[lo];
  }

  function seek(t) {
    var r = state.replay;
    state.replayTime = Math.max(r.start_s, Math.min(r.end_s, t));
    $('timeline').value = String(state.replayTime);
    text($('replay-time'), num(state.replayTime, 2) + ' / ' + num(r.end_s, 2) + ' s');
    render(frameAt(state.replayTime));
  }
  state.seek = seek;

  function play() {
    var last = null;
    function step(now) {
      if (!state.playing) { return; }
      if (last !== null) { seek(state.replayTime + (now - last) / 1000 * Number($('speed').value)); }
      last = now;
      if (state.replayTime >= state.replay.end_s) { togglePlay(); return; }
      requestAnimationFrame(step);
    }
    requestAnimationFrame(step);
  }

  function togglePlay() {
    state.playing = !state.playing;
    text($('play'), state.playing ? 'Pause' : 'Play');
    if (state.playing) { play(); }
  }

  function getJSON(path) {
    return fetch(path, { cache: 'no-store' }).then(function (r) {
      if (!r.ok) { throw new Error(path + ': HTTP ' + r.status); }
      return r.json();
    });
  }

  function startReplay(info) {
    $('replay-controls').hidden = false;
    setStatus('replay: ' + (info.source || 'trace'), 'ok');
    Promise.all([getJSON('/view/track.json'), getJSON('/view/replay.json')]).then(function (docs) {
      state.track = docs[0];
      state.replay = docs[1];
      var timeline = $('timeline');
      timeline.min = String(state.replay.start_s);
      timeline.max = String(state.replay.end_s);
      timeline.addEventListener('input', function () { seek(Number(timeline.value)); });
      $('play').addEventListener('click', togglePlay);
      seek(state.replay.start_s);
    }).catch(function (error) {
      setStatus('cannot load the trace: ' + error.message, 'bad');
    });
  }

  getJSON('/view/info').then(function (info) {
    state.mode = info.mode;
    text($('mode'), info.mode === 'replay' ? 'replay' : 'live view');
    if (info.mode === 'replay') { startReplay(info); } else { drawRoad(null); connect(); }
  }).catch(function () {
    state.mode = 'live';
    connect();
  });
})();
