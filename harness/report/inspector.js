/* Pixel inspector of an idm-harness scene page (inlined into the page; no network).
 *
 * Every image inside an element with class "pix" shares the scene's resolution.
 * Hovering one shows that pixel's values from every engine, the errors and the
 * flags in #inspector; a click pins the pixel (click again or Esc to unpin; the
 * arrow keys move a pinned pixel).  Links with class "px" and data-x / data-y
 * (the worst-pixel tables) pin their pixel.
 *
 * Data: see harness/report/inspector.py (JSON manifest + shuffled, deflated
 * typed arrays in base64).
 */
(function () {
  "use strict";
  var metaEl = document.getElementById("inspector-meta");
  var dataEl = document.getElementById("inspector-data");
  var panel = document.getElementById("inspector");
  if (!metaEl || !dataEl || !panel) return;
  var meta = JSON.parse(metaEl.textContent);
  var W = meta.width, H = meta.height;
  var data = null, pinned = null, last = null;
  var xyEl = panel.querySelector(".ins-xy");
  var stateEl = panel.querySelector(".ins-state");
  var bodyEl = panel.querySelector(".ins-body");
  var TITLES = { idm: "IDM", reference: "reference", bump: "bump" };

  function b64bytes(s) {
    var bin = atob(s.replace(/\s+/g, ""));
    var out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  function inflate(bytes) {
    if (typeof DecompressionStream === "undefined") {
      return Promise.reject(new Error("this browser has no DecompressionStream"));
    }
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer().then(function (b) { return new Uint8Array(b); });
  }

  function unshuffle(buf, off, nbytes, size) {
    var n = nbytes / size, out = new Uint8Array(nbytes);
    for (var k = 0; k < size; k++) {
      var base = off + k * n;
      for (var i = 0; i < n; i++) out[i * size + k] = buf[base + i];
    }
    return out;
  }

  function half(h) {
    var s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
    if (e === 0) return s * Math.pow(2, -14) * (f / 1024);
    if (e === 31) return f ? NaN : s * Infinity;
    return s * Math.pow(2, e - 15) * (1 + f / 1024);
  }

  var CTORS = { float32: Float32Array, float64: Float64Array, uint8: Uint8Array, int8: Int8Array,
                uint16: Uint16Array, int16: Int16Array, uint32: Uint32Array, int32: Int32Array };

  function decode(buf) {
    var out = {};
    meta.arrays.forEach(function (a) {
      var bytes = unshuffle(buf, a.offset, a.bytes, a.itemsize), arr;
      if (a.dtype === "float16") {
        var u = new Uint16Array(bytes.buffer);
        arr = new Float32Array(u.length);
        for (var i = 0; i < u.length; i++) arr[i] = half(u[i]);
      } else {
        arr = new CTORS[a.dtype](bytes.buffer);
      }
      out[a.name] = { arr: arr, comps: a.comps };
    });
    return out;
  }

  function get(name, i) {
    var a = data[name];
    if (!a) return undefined;
    if (a.comps === 1) return a.arr[i];
    return Array.prototype.slice.call(a.arr.subarray(i * a.comps, (i + 1) * a.comps));
  }

  function num(v, d) {
    d = d || 6;
    if (v === undefined || v === null || Number.isNaN(v)) return "—";
    if (!isFinite(v)) return v > 0 ? "∞" : "−∞";
    if (v === 0) return "0";
    var a = Math.abs(v);
    if (a >= 1e-3 && a < 1e5) return String(Number(v.toPrecision(d)));
    return v.toExponential(d - 1);
  }

  function vec(v, d) {
    if (!v || v.some(function (x) { return Number.isNaN(x); })) return "—";
    return v.map(function (x) { return num(x, d || 5); }).join(", ");
  }

  function rayDir(x, y) {
    var c = meta.camera, t = Math.tan(c.fov_y_deg * Math.PI / 360);
    var sx = (2 * (x + 0.5) / W - 1) * t * W / H, sy = (1 - 2 * (y + 0.5) / H) * t;
    var d = [0, 1, 2].map(function (k) { return c.forward[k] + sx * c.right[k] + sy * c.up[k]; });
    var n = Math.hypot(d[0], d[1], d[2]);
    return d.map(function (q) { return q / n; });
  }

  var TANGENT_BIT = Number(Object.keys(meta.flags).filter(function (b) {
    return meta.flags[b] === "tangent";
  })[0] || 0);

  function flagNames(f) {
    var names = [];
    Object.keys(meta.flags).forEach(function (b) { if (f & Number(b)) names.push(meta.flags[b]); });
    return names.length ? names.join(", ") : "—";
  }

  function esc(s) {
    return String(s).replace(/[&<>"]/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c];
    });
  }

  function row(label, cells, cls) {
    return "<tr" + (cls ? ' class="' + cls + '"' : "") + "><th>" + esc(label) + "</th>" +
      cells.map(function (c) { return "<td>" + c + "</td>"; }).join("") + "</tr>";
  }

  function show(x, y) {
    last = [x, y];
    xyEl.textContent = "(" + x + ", " + y + ")";
    if (!data) { bodyEl.innerHTML = "<p>loading pixel data…</p>"; return; }
    var i = y * W + x, engines = meta.engines, dir = rayDir(x, y), eye = meta.camera.eye;
    var head = "<tr><th></th>" + engines.map(function (e) { return "<th>" + TITLES[e] + "</th>"; }).join("") + "</tr>";
    var rows = [];
    function per(label, f) { rows.push(row(label, engines.map(function (e) { return f(e); }))); }
    var hits = {};
    engines.forEach(function (e) { hits[e] = get(e + ".object_id", i) >= 0; });
    per("hit", function (e) { return hits[e] ? "yes" : "<span class=miss>miss</span>"; });
    per("object", function (e) {
      var k = get(e + ".object_id", i);
      return k >= 0 ? esc(meta.objects[k] || k) : "—";
    });
    per("t", function (e) { return num(get(e + ".t", i), 8); });
    per("position (eye + t·d)", function (e) {
      var t = get(e + ".t", i);
      return hits[e] ? vec([0, 1, 2].map(function (k) { return eye[k] + t * dir[k]; }), 6) : "—";
    });
    per("geometric normal", function (e) { return hits[e] ? vec(get(e + ".normal", i), 4) : "—"; });
    per("Blinn normal", function (e) { return hits[e] ? vec(get(e + ".shading_normal", i), 4) : "—"; });
    per("u, v", function (e) { return hits[e] ? vec(get(e + ".uv", i), 7) : "—"; });
    per("texel (column, row)", function (e) {
      var k = get(e + ".object_id", i), uv = get(e + ".uv", i);
      if (!hits[e] || !meta.textures[k] || !uv) return "—";
      var th = meta.textures[k][0], tw = meta.textures[k][1];
      return Math.floor(uv[0] * tw) + ", " + Math.floor(uv[1] * th);
    });
    per("height T", function (e) { return hits[e] ? num(get(e + ".height", i), 7) : "—"; });
    per("shadowed lights", function (e) {
      if (!hits[e] || !meta.lights) return "—";
      var b = get(e + ".shadow", i), out = [];
      if (b === undefined) return "—";
      for (var k = 0; k < meta.lights; k++) out.push("L" + k + (b & (1 << k) ? " ■" : " □"));
      return out.join(" ");
    });
    per("flags", function (e) { return esc(flagNames(get(e + ".flags", i))); });
    per("steps", function (e) { return num(get(e + ".steps", i)); });
    per("proven bound", function (e) {
      var b = get(e + ".bound", i), u = get(e + ".uncertain", i);
      if (u === undefined) return "—";
      if (u & 1) return "<b class=bad>unproven hit</b>";
      var s = Number.isNaN(b) ? "not certified" : num(b, 3);
      if (get(e + ".flags", i) & TANGENT_BIT) s = "tangent within float64 (hit or miss): touch ± " + s;
      return (u & 2) ? s + " (<b class=bad>shadow unproven</b>)" : s;
    });
    per("colour (sRGB)", function (e) {
      var c = get(e + ".rgb", i);
      if (!c) return "—";
      return '<span class="sw" style="background:rgb(' + c.join(",") + ')"></span>' + c.join(", ");
    });
    var html = "<table class=ins>" + head + rows.join("") + "</table>";
    var m = get("mask", i), errs = [];
    errs.push(row("coverage", [(m & 1) ? "<b class=bad>mismatch</b>" + ((m & 2) ? " (within 1 px of a silhouette)" : " (away from silhouettes)") : "agree"]));
    errs.push(row("shadow", [(m & 4) ? "<b class=bad>mismatch</b>" + ((m & 8) ? " (within 1 px of a shadow boundary)" : " (away from boundaries)") : "agree"]));
    meta.maps.forEach(function (mp) {
      var v = get("err." + mp.name, i);
      errs.push(row(mp.label, [num(v, 5) + (Number.isNaN(v) ? "" : " " + esc(mp.unit))]));
    });
    if (data["bump_err.image_error"]) {
      errs.push(row("bump image error", [num(get("bump_err.image_error", i), 5) + " sRGB"]));
    }
    html += "<h4>IDM vs reference</h4><table class=\"ins err\">" + errs.join("") + "</table>";
    bodyEl.innerHTML = html;
    marks(x, y);
  }

  function marks(x, y) {
    document.querySelectorAll(".pix .mark").forEach(function (mk) {
      mk.style.left = (100 * x / W) + "%";
      mk.style.top = (100 * y / H) + "%";
      mk.style.width = (100 / W) + "%";
      mk.style.height = (100 / H) + "%";
      mk.style.display = "block";
      mk.classList.toggle("pinned", !!pinned);
    });
  }

  function pixelAt(el, ev) {
    var r = el.getBoundingClientRect();
    var x = Math.floor((ev.clientX - r.left) / r.width * W);
    var y = Math.floor((ev.clientY - r.top) / r.height * H);
    return [Math.min(Math.max(x, 0), W - 1), Math.min(Math.max(y, 0), H - 1)];
  }

  function setState() {
    stateEl.textContent = pinned ? "pinned — click again or Esc to release, arrows move"
                                 : "hover an image; click to pin";
  }

  document.querySelectorAll(".pix").forEach(function (el) {
    el.addEventListener("mousemove", function (ev) {
      if (pinned) return;
      var p = pixelAt(el, ev);
      show(p[0], p[1]);
    });
    el.addEventListener("click", function (ev) {
      var p = pixelAt(el, ev);
      pinned = pinned && pinned[0] === p[0] && pinned[1] === p[1] ? null : p;
      setState();
      show(p[0], p[1]);
    });
  });
  document.querySelectorAll("a.px").forEach(function (a) {
    a.addEventListener("click", function (ev) {
      ev.preventDefault();
      pinned = [Number(a.dataset.x), Number(a.dataset.y)];
      setState();
      show(pinned[0], pinned[1]);
    });
  });
  document.addEventListener("keydown", function (ev) {
    if (!pinned) return;
    var d = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[ev.key];
    if (ev.key === "Escape") { pinned = null; setState(); return; }
    if (!d) return;
    ev.preventDefault();
    pinned = [Math.min(Math.max(pinned[0] + d[0], 0), W - 1), Math.min(Math.max(pinned[1] + d[1], 0), H - 1)];
    show(pinned[0], pinned[1]);
  });

  stateEl.textContent = "loading pixel data…";
  inflate(b64bytes(dataEl.textContent)).then(function (buf) {
    data = decode(buf);
    panel.dataset.ready = "1";
    setState();
    if (last) show(last[0], last[1]);
  }).catch(function (err) {
    stateEl.textContent = "pixel data could not be read: " + err.message;
    console.error("idm-harness inspector: " + err.message);
  });
})();
