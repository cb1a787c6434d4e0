/* refit_pipeline report: the 3D view of a refit (WebGL 1, no library, works from file://).
 *
 * Every report cell with a "3D" button names its meshes in data attributes: the target body
 * and the refit (data-body, data-refit), the source body and garment (data-source-body,
 * data-source), and the shape in them (data-shape, "frame 1"). Each is a payload script
 * (report/gltf.py) that calls refitViewer.receive(path, base64 of a gzipped glb); it is
 * loaded when a view first needs it. Drag to turn, shift-drag or right-drag to pan, wheel to
 * zoom; keys: s source / refit (each framed on its own garment, as the pictures are), h heat
 * map, b body, Esc close. The overlay's data-state is
 * "loading", "drawn" or "error: ..." (the report's browser test reads it).
 */
(function () {
  "use strict";

  var pending = {};   // payload path -> {resolve, reject}
  var loaded = {};    // payload path -> Promise of {shapes, triangles}
  var uploaded = {};  // payload path + "|" + shape -> its GPU buffers: a mesh shown again is not uploaded again

  window.refitViewer = {
    receive: function (key, packed) {
      var p = pending[key];
      if (p) { delete pending[key]; p.resolve(packed); }
    }
  };

  function fetchPayload(path) {
    if (!loaded[path]) {
      loaded[path] = new Promise(function (resolve, reject) {
        pending[path] = { resolve: resolve, reject: reject };
        var s = document.createElement("script");
        s.src = path;
        s.onerror = function () { delete pending[path]; reject(new Error("cannot load " + path)); };
        document.head.appendChild(s);
      }).then(inflate).then(parseGlb);
    }
    return loaded[path];
  }

  function inflate(packed) {
    var bin = atob(packed), bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer();
  }

  // The glb layout report/gltf.py writes: one index accessor, per node a mesh whose
  // POSITION is normalised uint16 (node scale/translation undo it), optional COLOR_0 bytes.
  function parseGlb(buf) {
    var dv = new DataView(buf);
    if (dv.getUint32(0, true) !== 0x46546c67 || dv.getUint32(4, true) !== 2) throw new Error("not a glTF 2.0 binary");
    var jlen = dv.getUint32(12, true);
    var doc = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 20, jlen)));
    var binStart = 20 + jlen + 8;

    function view(i) {
      var acc = doc.accessors[i], bv = doc.bufferViews[acc.bufferView];
      return { acc: acc, offset: binStart + bv.byteOffset + (acc.byteOffset || 0), stride: bv.byteStride || 0 };
    }
    var shapes = {}, triangles = null;
    doc.nodes.forEach(function (node) {
      var prim = doc.meshes[node.mesh].primitives[0];
      if (!triangles) {
        var iv = view(prim.indices);
        triangles = iv.acc.componentType === 5125
          ? new Uint32Array(buf.slice(iv.offset, iv.offset + 4 * iv.acc.count))
          : new Uint16Array(buf.slice(iv.offset, iv.offset + 2 * iv.acc.count));
      }
      var pv = view(prim.attributes.POSITION), n = pv.acc.count, pos = new Float32Array(3 * n);
      var raw = new Uint16Array(buf, pv.offset, (n - 1) * pv.stride / 2 + 3);
      var step = pv.stride / 2, sc = node.scale, tr = node.translation;
      for (var v = 0; v < n; v++) {
        for (var k = 0; k < 3; k++) pos[3 * v + k] = raw[v * step + k] / 65535 * sc[k] + tr[k];
      }
      var colors = null;
      if (prim.attributes.COLOR_0 !== undefined) {
        var cv = view(prim.attributes.COLOR_0);
        colors = new Uint8Array(buf.slice(cv.offset, cv.offset + 4 * n));
      }
      shapes[node.name] = { positions: pos, colors: colors };
    });
    return { shapes: shapes, triangles: triangles };
  }

  function normals(pos, tri) {
    var nrm = new Float32Array(pos.length);
    for (var t = 0; t < tri.length; t += 3) {
      var a = 3 * tri[t], b = 3 * tri[t + 1], c = 3 * tri[t + 2];
      var ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
      var wx = pos[c] - pos[a], wy = pos[c + 1] - pos[a + 1], wz = pos[c + 2] - pos[a + 2];
      var nx = uy * wz - uz * wy, ny = uz * wx - ux * wz, nz = ux * wy - uy * wx;
      [a, b, c].forEach(function (i) { nrm[i] += nx; nrm[i + 1] += ny; nrm[i + 2] += nz; });
    }
    for (var i = 0; i < nrm.length; i += 3) {
      var l = Math.hypot(nrm[i], nrm[i + 1], nrm[i + 2]) || 1;
      nrm[i] /= l; nrm[i + 1] /= l; nrm[i + 2] /= l;
    }
    return nrm;
  }

  var VERTEX = [
    "attribute vec3 p; attribute vec3 n; attribute vec4 c;",
    "uniform mat4 mv; uniform mat4 proj; uniform vec4 tint; uniform float useColor;",
    "varying vec3 vn; varying vec4 vc;",
    "void main() { vn = (mv * vec4(n, 0.0)).xyz; vc = mix(tint, c, useColor); gl_Position = proj * mv * vec4(p, 1.0); }"
  ].join("\n");
  var FRAGMENT = [
    "precision mediump float; varying vec3 vn; varying vec4 vc;",
    "void main() {",
    "  vec3 nn = normalize(vn);",
    "  float key = abs(dot(nn, normalize(vec3(0.3, 0.5, 1.0))));",  // two-sided: garments are open
    "  float fill = abs(dot(nn, normalize(vec3(-0.6, -0.2, 0.4))));",
    "  gl_FragColor = vec4(vc.rgb * (0.28 + 0.62 * key + 0.18 * fill), 1.0);",
    "}"
  ].join("\n");

  function Viewer(canvas) {
    var gl = canvas.getContext("webgl", { antialias: true });
    if (!gl) throw new Error("this browser has no WebGL");
    this.gl = gl;
    this.uint32 = !!gl.getExtension("OES_element_index_uint");
    var prog = gl.createProgram();
    [[gl.VERTEX_SHADER, VERTEX], [gl.FRAGMENT_SHADER, FRAGMENT]].forEach(function (s) {
      var sh = gl.createShader(s[0]);
      gl.shaderSource(sh, s[1]);
      gl.compileShader(sh);
      if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(sh));
      gl.attachShader(prog, sh);
    });
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    this.prog = prog;
    this.loc = {};
    var self = this;
    ["p", "n", "c"].forEach(function (a) { self.loc[a] = gl.getAttribLocation(prog, a); });
    ["mv", "proj", "tint", "useColor"].forEach(function (u) { self.loc[u] = gl.getUniformLocation(prog, u); });
    this.canvas = canvas;
    this.items = [];
    this.yaw = 0; this.pitch = 0.1; this.distance = 1; this.center = [0, 0, 0]; this.pan = [0, 0];
  }

  Viewer.prototype.upload = function (shape, triangles) {
    var gl = this.gl;
    if (triangles instanceof Uint32Array && !this.uint32) throw new Error("this browser cannot draw meshes this large");
    function buffer(target, data) {
      var b = gl.createBuffer();
      gl.bindBuffer(target, b);
      gl.bufferData(target, data, gl.STATIC_DRAW);
      return b;
    }
    return {
      p: buffer(gl.ARRAY_BUFFER, shape.positions),
      n: buffer(gl.ARRAY_BUFFER, normals(shape.positions, triangles)),
      c: shape.colors ? buffer(gl.ARRAY_BUFFER, shape.colors) : null,
      i: buffer(gl.ELEMENT_ARRAY_BUFFER, triangles),
      count: triangles.length,
      type: triangles instanceof Uint32Array ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT,
      positions: shape.positions
    };
  };

  // centre on the garment, at a distance that shows all of it; the turn is kept
  Viewer.prototype.frame = function (positions) {
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (var i = 0; i < positions.length; i += 3) {
      for (var k = 0; k < 3; k++) {
        lo[k] = Math.min(lo[k], positions[i + k]); hi[k] = Math.max(hi[k], positions[i + k]);
      }
    }
    this.center = [0, 1, 2].map(function (k) { return (lo[k] + hi[k]) / 2; });
    this.distance = 1.9 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    this.pan = [0, 0];
  };

  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
  }

  Viewer.prototype.modelView = function () {
    var cy = Math.cos(this.yaw), sy = Math.sin(this.yaw), cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    // rotation: yaw about +Y, then pitch about +X (column-major)
    var r = [cy, sy * sp, -sy * cp, 0, 0, cp, sp, 0, sy, -cy * sp, cy * cp, 0];
    var c = this.center, t = [];
    for (var k = 0; k < 3; k++) t[k] = -(r[k] * c[0] + r[4 + k] * c[1] + r[8 + k] * c[2]);
    return [r[0], r[1], r[2], 0, r[4], r[5], r[6], 0, r[8], r[9], r[10], 0,
            t[0] + this.pan[0], t[1] + this.pan[1], t[2] - this.distance, 1];
  };

  Viewer.prototype.draw = function (items) {
    var gl = this.gl, canvas = this.canvas, dpr = window.devicePixelRatio || 1;
    var w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.965, 0.965, 0.955, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.useProgram(this.prog);
    var L = this.loc;
    gl.uniformMatrix4fv(L.proj, false, perspective(0.6, w / h, this.distance / 50, this.distance * 6));
    gl.uniformMatrix4fv(L.mv, false, this.modelView());
    items.forEach(function (it) {
      var m = it.mesh;
      gl.bindBuffer(gl.ARRAY_BUFFER, m.p); gl.enableVertexAttribArray(L.p);
      gl.vertexAttribPointer(L.p, 3, gl.FLOAT, false, 0, 0);
      gl.bindBuffer(gl.ARRAY_BUFFER, m.n); gl.enableVertexAttribArray(L.n);
      gl.vertexAttribPointer(L.n, 3, gl.FLOAT, false, 0, 0);
      if (m.c && it.heat) {
        gl.bindBuffer(gl.ARRAY_BUFFER, m.c); gl.enableVertexAttribArray(L.c);
        gl.vertexAttribPointer(L.c, 4, gl.UNSIGNED_BYTE, true, 0, 0);
        gl.uniform1f(L.useColor, 1);
      } else {
        gl.disableVertexAttribArray(L.c); gl.vertexAttrib4f(L.c, 0, 0, 0, 1);
        gl.uniform1f(L.useColor, 0);
      }
      gl.uniform4fv(L.tint, it.tint);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, m.i);
      gl.drawElements(gl.TRIANGLES, m.count, m.type, 0);
    });
  };

  // --- the overlay -------------------------------------------------------------------
  var overlay, canvas, title, status, viewer, current = null;
  var SKIN = [0.87, 0.72, 0.60, 1], GREY = [0.80, 0.80, 0.80, 1];

  function button(label, onclick) {
    var b = document.createElement("button");
    b.type = "button"; b.textContent = label; b.onclick = onclick;
    return b;
  }

  function buildOverlay() {
    overlay = document.createElement("div");
    overlay.id = "v3d"; overlay.setAttribute("role", "dialog"); overlay.hidden = true;
    var bar = document.createElement("div"); bar.className = "v3d-bar";
    title = document.createElement("b");
    status = document.createElement("span"); status.className = "v3d-status";
    bar.append(title,
      button("source / refit (s)", function () { toggle("source"); }),
      button("heat map (h)", function () { toggle("heat"); }),
      button("body (b)", function () { toggle("body"); }),
      button("close (Esc)", close), status);
    canvas = document.createElement("canvas");
    overlay.append(bar, canvas);
    document.body.appendChild(overlay);
    var drag = null;
    canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    canvas.addEventListener("pointerdown", function (e) {
      drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
      canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener("pointermove", function (e) {
      if (!drag || !viewer) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        var s = viewer.distance / canvas.clientHeight * 0.6;
        viewer.pan[0] += dx * s; viewer.pan[1] -= dy * s;
      } else {
        viewer.yaw += dx * 0.01;
        viewer.pitch = Math.max(-1.5, Math.min(1.5, viewer.pitch + dy * 0.01));
      }
      redraw();
    });
    canvas.addEventListener("pointerup", function () { drag = null; });
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      if (viewer) { viewer.distance *= Math.exp(e.deltaY * 0.001); redraw(); }
    }, { passive: false });
    document.addEventListener("keydown", function (e) {
      if (overlay.hidden) return;
      if (e.key === "Escape") close();
      else if (e.key === "s") toggle("source");
      else if (e.key === "h") toggle("heat");
      else if (e.key === "b") toggle("body");
    });
    window.addEventListener("resize", redraw);
  }

  function setState(state) {
    overlay.dataset.state = state;
    status.textContent = state === "drawn" ? "" : state;
  }

  function close() { overlay.hidden = true; document.body.style.overflow = ""; }

  function toggle(what) {
    if (!current || !current.meshes) return;
    current[what] = !current[what];
    if (what === "source") viewer.frame(current.meshes[current.source ? "source" : "refit"].positions);
    redraw();
  }

  function redraw() {
    if (!current || !current.meshes || overlay.hidden) return;
    var m = current.meshes, side = current.source ? "source" : "refit", items = [];
    var heat = current.heat && side === "refit";  // the heat maps are of the refit
    if (current.body) items.push({ mesh: m[side + "Body"], tint: heat ? GREY : SKIN, heat: false });
    items.push({ mesh: m[side], tint: current.color, heat: heat });
    viewer.draw(items);
    title.textContent = current.label + (current.source ? " (source)" : "");
    setState("drawn");
  }

  function open(btn) {
    if (!overlay) buildOverlay();
    overlay.hidden = false; document.body.style.overflow = "hidden";
    var d = btn.dataset, shape = d.shape;
    current = { label: d.title, shape: shape, source: false, heat: true, body: true,
                color: (d.color || "0.9 0.9 0.9").split(" ").map(Number).concat([1]) };
    var mine = current;
    title.textContent = d.title;
    setState("loading");
    try {
      viewer = viewer || new Viewer(canvas);
    } catch (err) { setState("error: " + err.message); return; }
    var paths = [d.refit, d.body, d.source, d.sourceBody];
    Promise.all(paths.map(fetchPayload)).then(function (glbs) {
      if (current !== mine) return;
      var meshes = {};
      ["refit", "refitBody", "source", "sourceBody"].forEach(function (key, i) {
        var s = glbs[i].shapes[shape];
        if (!s) throw new Error(paths[i] + " has no shape " + shape);
        var id = paths[i] + "|" + shape;
        meshes[key] = uploaded[id] || (uploaded[id] = viewer.upload(s, glbs[i].triangles));
      });
      mine.meshes = meshes;
      viewer.frame(meshes.refit.positions);
      redraw();
    }).catch(function (err) { if (current === mine) setState("error: " + err.message); });
  }

  function ready() {
    if (typeof DecompressionStream === "undefined") return;  // no 3D view in this browser: the pictures stay
    Array.prototype.forEach.call(document.querySelectorAll("button[data-refit]"), function (b) {
      b.hidden = false;
      b.addEventListener("click", function () { open(b); });
    });
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", ready);
  else ready();
})();
