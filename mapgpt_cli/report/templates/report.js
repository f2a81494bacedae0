// The report's behaviour: filter and sort the episode table, and draw an episode's details on demand.
// Details are built with DOM calls and textContent only (never innerHTML), so logged text cannot inject markup.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("episode-data").textContent);
  var byId = new Map();
  data.episodes.forEach(function (e) { byId.set(e.id, e); });
  var table = document.getElementById("episodes");
  var tbody = table.tBodies[0];
  var rows = Array.prototype.slice.call(tbody.rows);
  var outcomeSel = document.getElementById("filter-outcome");
  var scanSel = document.getElementById("filter-scan");
  var search = document.getElementById("filter-text");
  var shown = document.getElementById("shown-count");
  var detail = document.getElementById("detail");
  var SVG = "http://www.w3.org/2000/svg";
  var haystack = new Map();
  data.episodes.forEach(function (e) {
    haystack.set(e.id, (e.id + " " + e.instr + " " + (e.target || "")).toLowerCase());
  });

  // -- filtering ---------------------------------------------------------------------------------
  function matches(row) {
    var d = row.dataset, outcome = outcomeSel.value;
    if (outcome === "success" && d.success !== "1") return false;
    if (outcome === "failure" && d.success !== "0") return false;
    if (outcome === "api_error" && d.status !== "api_error") return false;
    if (outcome === "parse_fallback" && d.fallback !== "1") return false;
    if (scanSel.value && d.scan !== scanSel.value) return false;
    var words = search.value.trim().toLowerCase().split(/\s+/).filter(Boolean);
    var text = haystack.get(d.instrId) || "";
    return words.every(function (w) { return text.indexOf(w) >= 0; });
  }
  function applyFilters() {
    var n = 0;
    rows.forEach(function (row) { var ok = matches(row); row.hidden = !ok; if (ok) n += 1; });
    shown.textContent = String(n);
  }
  outcomeSel.addEventListener("change", applyFilters);
  scanSel.addEventListener("change", applyFilters);
  search.addEventListener("input", applyFilters);

  // -- sorting -----------------------------------------------------------------------------------
  Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, column) {
    th.addEventListener("click", function () {
      var descending = th.classList.contains("asc");
      Array.prototype.forEach.call(th.parentNode.cells, function (c) { c.classList.remove("asc", "desc"); });
      th.classList.add(descending ? "desc" : "asc");
      var numeric = th.dataset.type === "num";
      var key = function (row) {
        var cell = row.cells[column];
        return numeric ? parseFloat(cell.dataset.v) : cell.textContent;
      };
      rows.sort(function (a, b) {
        var x = key(a), y = key(b);
        var order = numeric ? x - y : String(x).localeCompare(String(y), undefined, { numeric: true });
        return descending ? -order : order;
      });
      var fragment = document.createDocumentFragment();
      rows.forEach(function (row) { fragment.appendChild(row); });
      tbody.appendChild(fragment);
    });
  });

  // -- building blocks ---------------------------------------------------------------------------
  function el(tag, attrs, text) {
    var node = document.createElement(tag);
    Object.keys(attrs || {}).forEach(function (k) { node.setAttribute(k, attrs[k]); });
    if (text !== undefined && text !== null) node.textContent = String(text);
    return node;
  }
  function svg(tag, attrs, text) {
    var node = document.createElementNS(SVG, tag);
    Object.keys(attrs || {}).forEach(function (k) { node.setAttribute(k, attrs[k]); });
    if (text !== undefined) node.textContent = String(text);
    return node;
  }
  function metres(d) { return d === null || d === undefined ? "–" : d.toFixed(2) + " m"; }

  // -- the top-down map --------------------------------------------------------------------------
  function drawMap(m) {
    var pad = 1.5, width = 620;
    var xs = m.xy.map(function (p) { return p[0]; }), ys = m.xy.map(function (p) { return p[1]; });
    var x0 = Math.min.apply(null, xs) - pad, x1 = Math.max.apply(null, xs) + pad;
    var y0 = Math.min.apply(null, ys) - pad, y1 = Math.max.apply(null, ys) + pad;
    var scale = width / Math.max(x1 - x0, 4);
    var height = Math.max(160, Math.min(620, (y1 - y0) * scale));
    scale = Math.min(scale, height / Math.max(y1 - y0, 1e-6));
    var px = function (k) { return [(m.xy[k][0] - x0) * scale, height - (m.xy[k][1] - y0) * scale]; };
    var root = svg("svg", { "class": "map", viewBox: "0 0 " + width + " " + height.toFixed(0), role: "img" });
    root.appendChild(svg("title", {}, "top-down map: north up, metres scaled to fit"));
    var defs = svg("defs");
    var marker = svg("marker", { id: "arrow", viewBox: "0 0 10 10", refX: "9", refY: "5", markerWidth: "7", markerHeight: "7", orient: "auto-start-reverse" });
    marker.appendChild(svg("path", { d: "M0,0 L10,5 L0,10 z", fill: "#1f5fbf" }));
    defs.appendChild(marker);
    root.appendChild(defs);
    m.edges.forEach(function (e) {
      var a = px(e[0]), b = px(e[1]);
      root.appendChild(svg("line", { "class": "edge", x1: a[0], y1: a[1], x2: b[0], y2: b[1] }));
    });
    if (m.gt.length > 1) {
      root.appendChild(svg("polyline", { "class": "gt", points: m.gt.map(function (k) { return px(k).join(","); }).join(" ") }));
    }
    m.xy.forEach(function (_, k) {
      var kind = k < m.stood ? "stood" : k < m.seen ? "cand" : "other";
      var p = px(k);
      var dot = svg("circle", { "class": "node " + kind, cx: p[0], cy: p[1], r: kind === "stood" ? 5 : 4 });
      dot.appendChild(svg("title", {}, m.ids[k] + " (z " + m.z[k] + " m)"));
      root.appendChild(dot);
    });
    m.goals.forEach(function (k) {
      var p = px(k), r = 9, pts = [];
      for (var i = 0; i < 10; i += 1) {
        var rad = i % 2 ? r * 0.45 : r, ang = -Math.PI / 2 + i * Math.PI / 5;
        pts.push((p[0] + rad * Math.cos(ang)).toFixed(1) + "," + (p[1] + rad * Math.sin(ang)).toFixed(1));
      }
      root.appendChild(svg("polygon", { "class": "goal", points: pts.join(" ") }));
    });
    // One line per move walked, so backtracking shows as a second arrow over the same edge.
    for (var i = 1; i < m.walk.length; i += 1) {
      var a = px(m.walk[i - 1]), b = px(m.walk[i]);
      var dx = b[0] - a[0], dy = b[1] - a[1], len = Math.sqrt(dx * dx + dy * dy) || 1, cut = Math.min(6, len / 3);
      root.appendChild(svg("line", {
        "class": "move", "data-move": String(i),
        x1: a[0] + dx / len * cut, y1: a[1] + dy / len * cut, x2: b[0] - dx / len * cut, y2: b[1] - dy / len * cut,
        "marker-end": "url(#arrow)"
      }));
    }
    if (m.walk.length) {
      var s = px(m.walk[0]), f = px(m.walk[m.walk.length - 1]);
      root.appendChild(svg("circle", { "class": "start", cx: s[0], cy: s[1], r: 10 }));
      root.appendChild(svg("rect", { "class": "final", x: f[0] - 4, y: f[1] - 4, width: 8, height: 8 }));
    }
    Object.keys(m.labels).forEach(function (k) {
      var p = px(Number(k));
      root.appendChild(svg("text", { "class": "step-label", x: p[0] + 7, y: p[1] - 7 }, m.labels[k].join(",")));
    });
    return root;
  }

  function legend() {
    var box = el("div", { "class": "legend" });
    [["#1f5fbf", "agent path (numbers: steps)"], ["rgba(44,160,44,0.45)", "ground truth"], ["#fff;border:1px solid #555", "seen as candidate"],
     ["#d62728", "goal"], ["transparent;border:2px solid #000", "start"]].forEach(function (item) {
      var span = el("span");
      span.appendChild(el("i", { style: "background:" + item[0] }));
      span.appendChild(document.createTextNode(item[1]));
      box.appendChild(span);
    });
    return box;
  }

  // -- one step ----------------------------------------------------------------------------------
  function drawStep(step) {
    var box = el("div", { "class": "step", "data-step": String(step.n) });
    var head = el("div", { "class": "head" }, "step " + step.n + ": " + (step.label ? step.label + ". " : "") + step.act);
    head.appendChild(el("span", { "class": "dist" }, "  · to goal after: " + metres(step.d)));
    box.appendChild(head);
    if (step.parse) box.appendChild(el("div", { "class": "warn" }, "parse: " + step.parse));
    if (step.err) box.appendChild(el("div", { "class": "warn" }, "error: " + step.err));
    [["opts", "options"], ["th", "thought"], ["pl", "plan"]].forEach(function (part) {
      if (!step[part[0]]) return;
      box.appendChild(el("div", { "class": "label" }, part[1]));
      box.appendChild(el("pre", {}, step[part[0]]));
    });
    Object.keys(step.ex || {}).forEach(function (key) {  // the agent's own step fields
      box.appendChild(el("div", { "class": "label" }, key));
      box.appendChild(el("pre", {}, step.ex[key]));
    });
    (step.img || []).forEach(function (pair) {
      var fig = el("figure");
      fig.appendChild(el("img", { src: data.images[pair[1]], alt: "Place " + pair[0], loading: "lazy" }));
      fig.appendChild(el("figcaption", {}, "Place " + pair[0]));
      box.appendChild(fig);
    });
    return box;
  }

  // -- the detail view ---------------------------------------------------------------------------
  function showEpisode(id) {
    var e = byId.get(id);
    if (!e) return;
    rows.forEach(function (row) { row.classList.toggle("selected", row.dataset.instrId === id); });
    var section = el("section", { "data-episode": id });
    section.appendChild(el("h3", {}, id + " · " + e.scan));
    section.appendChild(el("div", { "class": "instruction" }, e.instr));
    if (e.target) section.appendChild(el("p", {}, "Target object: " + e.target));
    if (e.err) section.appendChild(el("p", { "class": "warn" }, "episode error: " + e.err));
    section.appendChild(el("p", { "class": "note" }, "distance to goal at the start: " + metres(e.start_d) + "; " +
      (e.map.walk.length - 1) + " moves, " + e.steps.length + " decisions"));
    section.appendChild(drawMap(e.map));
    section.appendChild(legend());
    var steps = el("div", { "class": "steps" });
    e.steps.forEach(function (step) { steps.appendChild(drawStep(step)); });
    if (!e.steps.length) steps.appendChild(el("p", { "class": "note" }, "no steps were logged for this episode"));
    section.appendChild(steps);
    detail.replaceChildren(section);
    detail.scrollTop = 0;
    try { history.replaceState(null, "", "#ep-" + encodeURIComponent(id)); } catch (err) { /* some file:// setups refuse */ }
  }
  tbody.addEventListener("click", function (event) {
    var row = event.target.closest("tr[data-instr-id]");
    if (row) showEpisode(row.dataset.instrId);
  });
  tbody.addEventListener("keydown", function (event) {
    var row = event.target.closest("tr[data-instr-id]");
    if (row && event.key === "Enter") showEpisode(row.dataset.instrId);
  });
  if (location.hash.indexOf("#ep-") === 0) showEpisode(decodeURIComponent(location.hash.slice(4)));
})();
