// GuideNav route review: the drawing, the thumbnail strip, selection, the keyboard and edits.
// Plain JavaScript, no libraries. The server renders the keyframe panel and checks every edit;
// this file draws the route from the page's JSON, a part at a time, and posts the edits.
"use strict";
(() => {
  const SVG = "http://www.w3.org/2000/svg";
  const GONE = "The review server is not answering: is `guidenav map review` still running? "
    + "Nothing was changed; start it again and reload the page.";
  const token = document.querySelector('meta[name="guidenav-token"]').content;
  const messageBox = document.getElementById("message");

  function showMessage(text, isError) {
    messageBox.textContent = text;
    messageBox.className = isError ? "error" : "info";
    messageBox.hidden = false;
  }
  const pending = sessionStorage.getItem("guidenav-message");
  if (pending) {
    sessionStorage.removeItem("guidenav-message");
    showMessage(pending, false);
  }

  const section = document.querySelector("section.route");
  if (!section) return;
  const route = section.dataset.route;
  const revision = section.dataset.revision;
  const count = parseInt(section.dataset.count, 10);
  const hasOdometry = section.dataset.odometry === "yes";
  const data = JSON.parse(document.getElementById("route-drawing").textContent);
  const panel = document.getElementById("keyframe-panel");
  const map = document.getElementById("route-map");
  const overview = document.getElementById("route-overview");
  const strip = document.getElementById("strip");
  const track = strip.querySelector(".strip-track");
  const W = map.viewBox.baseVal.width;
  const H = map.viewBox.baseVal.height;
  const MARGIN = 28;
  const ORDER_COLUMNS = 25; // dots per row where there is no odometry
  const MIN_STEP = 4.5; // drawing units between neighbouring dots, at least, where it can be had
  // A long route is drawn a part at a time, each part fitted to the drawing, so that every dot
  // of a 5 km route is large enough to see and click; the overview shows the whole.
  const PART = partSize();
  const SLOT = 112; // px per thumbnail in the strip (CSS: width 104 + gap)

  let current = parseInt(section.dataset.selected, 10); // the keyframe the panel shows
  let anchor = current;
  let selection = [current];
  let target = current; // the keyframe asked for last: arrow keys step from it
  let asked = 0; // the newest keyframe panel asked for: older answers are dropped
  let part = Math.floor(current / PART);
  let drawnPart = -1;
  const shown = () => parseInt(panel.querySelector(".keyframe").dataset.kf, 10); // the panel's own

  const routeUrl = (name, kf) => `/route?name=${encodeURIComponent(name)}&kf=${kf}`;
  const colour = (i) => `hsl(${Math.round(120 * Math.min(data.score[i] / 0.6, 1))}, 75%, 42%)`;
  const el = (name, attrs, parent) => {
    const node = document.createElementNS(SVG, name);
    Object.entries(attrs).forEach(([key, value]) => node.setAttribute(key, value));
    if (parent) parent.appendChild(node);
    return node;
  };
  const pointList = (points) => points.map((p) => p.map((v) => v.toFixed(1)).join(",")).join(" ");
  const describe = (i) => [`keyframe ${i}`, data.flags[i], data.landmarks[i]].filter(Boolean).join(": ");

  // -- positions --------------------------------------------------------------------------
  function fit(indices, width, height, margin) {
    // Drawing coordinates of keyframes `indices`: odometry from above (north up, 1 m at least
    // each way, so a straight route is a line across), or, without it, rows in teach order.
    if (data.layout === "odometry") {
      const xs = indices.map((i) => data.x[i]);
      const ys = indices.map((i) => -data.y[i]); // the drawing's y grows downwards
      const [x0, y0] = [Math.min(...xs), Math.min(...ys)];
      const [dx, dy] = [Math.max(...xs) - x0, Math.max(...ys) - y0];
      const scale = Math.min((width - 2 * margin) / Math.max(dx, 1), (height - 2 * margin) / Math.max(dy, 1));
      const [ox, oy] = [(width - scale * dx) / 2, (height - scale * dy) / 2];
      return indices.map((_, n) => [ox + scale * (xs[n] - x0), oy + scale * (ys[n] - y0)]);
    }
    if (height < 200) { // the overview: one line, start to end
      const step = (width - 2 * margin) / Math.max(indices.length - 1, 1);
      return indices.map((_, n) => [margin + step * n, height / 2]);
    }
    const columns = Math.min(ORDER_COLUMNS, indices.length);
    const rows = Math.ceil(indices.length / columns);
    const dx = (width - 2 * margin) / Math.max(columns - 1, 1);
    const dy = Math.min((height - 2 * margin) / Math.max(rows - 1, 1), 90);
    return indices.map((_, n) => {
      const [row, col] = [Math.floor(n / columns), n % columns];
      const x = row % 2 === 0 ? col : columns - 1 - col; // back and forth, like a strip folded
      return [margin + dx * x, margin + dy * row];
    });
  }

  function medianStep(points) {
    const steps = points.slice(1).map((p, n) => Math.hypot(p[0] - points[n][0], p[1] - points[n][1]));
    return steps.length ? steps.sort((a, b) => a - b)[Math.floor(steps.length / 2)] : Infinity;
  }

  function partSize() {
    // The most keyframes a part may hold with its dots still MIN_STEP apart in every part: the
    // whole route where it can (a few hundred keyframes usually), else 300, 150, 100 or 60.
    if (data.layout !== "odometry") return count <= 150 ? count : 150; // rows of 25: 6 rows fit
    const all = Array.from({ length: count }, (_, i) => i);
    const spaced = (size) => {
      for (let lo = 0; lo < count; lo += size) {
        if (medianStep(fit(all.slice(lo, lo + size), W, H, MARGIN)) < MIN_STEP) return false;
      }
      return true;
    };
    return [count, 300, 150, 100].find((size) => size <= count && spaced(size)) || Math.min(60, count);
  }

  function radius(points) {
    // Half the typical spacing of neighbouring dots, within 2.25..7: dense parts stay readable.
    const step = medianStep(points);
    return Number.isFinite(step) ? Math.min(Math.max(0.5 * step, 2.25), 7) : 7;
  }

  function place(text, x, y, r, side, placed) {
    // Puts a label beside its dot: above on its side, else below, else on the other side,
    // wherever it overlaps no label placed before; then moves it wholly inside the drawing.
    const overlaps = (a) => placed.some((b) => a.x < b.x + b.width && b.x < a.x + a.width
      && a.y < b.y + b.height && b.y < a.y + a.height);
    const put = ([s, up]) => {
      text.setAttribute("x", x + s * (r + 4));
      text.setAttribute("y", up < 0 ? y - r - 4 : y + r + 14);
      text.setAttribute("text-anchor", s > 0 ? "start" : "end");
      const box = text.getBBox();
      const dx = Math.max(2 - box.x, Math.min(0, W - 2 - (box.x + box.width)));
      const dy = Math.max(2 - box.y, Math.min(0, H - 2 - (box.y + box.height)));
      text.setAttribute("x", x + s * (r + 4) + dx);
      text.setAttribute("y", parseFloat(text.getAttribute("y")) + dy);
      return text.getBBox();
    };
    const tries = [[side, -1], [side, 1], [-side, -1], [-side, 1]];
    if (!tries.some((t) => !overlaps(put(t)))) put(tries[0]);
    placed.push(text.getBBox());
  }

  // -- the drawing ------------------------------------------------------------------------
  let positions = new Map(); // keyframe -> [x, y] in the drawn part
  function partRange(p) {
    return [p * PART, Math.min((p + 1) * PART, count)];
  }

  function drawPart() {
    const [lo, hi] = partRange(part);
    const indices = Array.from({ length: hi - lo }, (_, n) => lo + n);
    const points = fit(indices, W, H, MARGIN);
    const r = radius(points);
    positions = new Map(indices.map((i, n) => [i, points[n]]));
    map.replaceChildren();
    el("polyline", { class: "path", points: pointList(points) }, map);
    const dots = el("g", { class: "dots" }, map);
    indices.forEach((i, n) => {
      let cls = "kf";
      if (data.flags[i]) cls += " flagged";
      if (data.landmarks[i]) cls += " marked";
      const [cx, cy] = points[n].map((v) => v.toFixed(1));
      const dot = el("circle", { class: cls, cx, cy, r: r.toFixed(1), fill: colour(i), "data-kf": i }, dots);
      el("title", {}, dot).textContent = `${describe(i)} · quality ${data.score[i].toFixed(2)}`;
    });
    // the labels come after the dots, so they are drawn above them, each with a white halo
    const labels = el("g", { class: "labels" }, map);
    const placed = [];
    const label = (i, text, cls, side) => {
      const [x, y] = positions.get(i);
      const node = el("text", { class: cls }, labels);
      node.textContent = text;
      place(node, x, y, r, side, placed);
    };
    if (positions.has(0)) label(0, "start", "end-label", 1);
    if (positions.has(count - 1)) label(count - 1, "end", "end-label", 1);
    Object.entries(data.landmarks).forEach(([i, text]) => {
      if (positions.has(+i)) label(+i, text, "landmark-label", -1);
    });
    drawnPart = part;
    const parts = document.getElementById("parts");
    if (count > PART) {
      parts.hidden = false;
      document.getElementById("part-label").textContent = `keyframes ${lo}..${hi - 1} of 0..${count - 1}`;
      document.getElementById("part-earlier").disabled = part === 0;
      document.getElementById("part-later").disabled = hi >= count;
    }
  }

  let overviewPoints = [];
  function drawOverview() {
    if (count <= PART) return;
    overview.removeAttribute("hidden");
    const oh = overview.viewBox.baseVal.height;
    overviewPoints = fit(Array.from({ length: count }, (_, i) => i), W, oh, 10);
    overview.replaceChildren();
    el("polyline", { class: "path", points: pointList(overviewPoints) }, overview);
    el("polyline", { class: "part" }, overview);
    Object.keys(data.flags).forEach((i) => {
      el("circle", { class: "flagged", cx: overviewPoints[i][0], cy: overviewPoints[i][1], r: 2 }, overview);
    });
    el("circle", { class: "current", r: 5 }, overview);
  }

  function highlight() {
    if (part !== drawnPart) drawPart();
    map.querySelectorAll("circle.kf").forEach((dot) => {
      const kf = parseInt(dot.dataset.kf, 10);
      dot.classList.toggle("selected", selection.includes(kf));
      dot.classList.toggle("current", kf === current);
    });
    // a range is drawn as a broad band under its dots, so it reads at a glance
    map.querySelector(".selection-band")?.remove();
    const inPart = selection.filter((i) => positions.has(i));
    if (selection.length > 1 && inPart.length) {
      const band = el("polyline", {
        class: "selection-band",
        points: pointList(inPart.map((i) => positions.get(i))),
        "data-range": `${selection[0]}..${selection[selection.length - 1]}`,
      });
      map.insertBefore(band, map.querySelector("g.dots"));
    }
    map.setAttribute("aria-valuenow", current);
    map.setAttribute("aria-valuetext", describe(current));
    if (overviewPoints.length) {
      const [lo, hi] = partRange(part);
      overview.querySelector("polyline.part").setAttribute("points", pointList(overviewPoints.slice(lo, hi)));
      const dot = overview.querySelector("circle.current");
      dot.setAttribute("cx", overviewPoints[current][0]);
      dot.setAttribute("cy", overviewPoints[current][1]);
    }
    strip.querySelectorAll("img").forEach((img) => {
      const kf = parseInt(img.dataset.kf, 10);
      img.classList.toggle("selected", selection.includes(kf));
    });
  }

  // -- the thumbnail strip: only the thumbnails near what is on screen are in the page ------
  track.style.width = `${count * SLOT}px`;
  function fillStrip() {
    const first = Math.max(0, Math.floor(strip.scrollLeft / SLOT) - 8);
    const last = Math.min(count - 1, Math.ceil((strip.scrollLeft + strip.clientWidth) / SLOT) + 8);
    track.querySelectorAll("img").forEach((img) => {
      const kf = parseInt(img.dataset.kf, 10);
      if (kf < first || kf > last) img.remove();
    });
    const have = new Set([...track.querySelectorAll("img")].map((img) => parseInt(img.dataset.kf, 10)));
    for (let kf = first; kf <= last; kf += 1) {
      if (have.has(kf)) continue;
      const img = document.createElement("img");
      img.src = `/thumb?name=${encodeURIComponent(route)}&kf=${kf}`;
      img.alt = describe(kf);
      img.dataset.kf = kf;
      img.style.left = `${kf * SLOT}px`;
      if (data.flags[kf]) img.classList.add("flagged");
      if (selection.includes(kf)) img.classList.add("selected");
      track.appendChild(img);
    }
  }
  function stripTo(kf) {
    const left = kf * SLOT;
    if (left < strip.scrollLeft || left + SLOT > strip.scrollLeft + strip.clientWidth) {
      strip.scrollLeft = left - (strip.clientWidth - SLOT) / 2;
    }
    fillStrip();
  }
  let filling = false;
  strip.addEventListener("scroll", () => {
    if (filling) return;
    filling = true;
    requestAnimationFrame(() => { filling = false; fillStrip(); });
  }, { passive: true });
  strip.addEventListener("click", (event) => {
    if (event.target.tagName === "IMG") select(parseInt(event.target.dataset.kf, 10), event.shiftKey);
  });

  // -- what a drop would leave ------------------------------------------------------------
  function preview() {
    const after = document.getElementById("after");
    const dropButton = document.getElementById("drop");
    if (!after || !dropButton) return; // read-only: nothing can be dropped
    dropButton.textContent = selection.length > 1
      ? `Drop the ${selection.length} selected keyframes (${selection[0]}..${selection[selection.length - 1]})`
      : `Drop keyframe ${current}`;
    const dropped = new Set(selection);
    const keep = data.bytes.map((_, i) => i).filter((i) => !dropped.has(i));
    if (!keep.length) {
      after.textContent = "Dropping every keyframe is refused: teach the route again instead.";
      after.hidden = false;
      return;
    }
    const bytes = keep.reduce((sum, i) => sum + data.bytes[i], 0);
    let text = `Dropping ${selection.length === 1 ? `keyframe ${current}` : `${selection.length} keyframes`} `
      + `would leave ${keep.length} keyframes, ${(bytes / 1e6).toFixed(2)} MB`;
    if (hasOdometry) {
      const distances = keep.map((i) => data.distance[i]);
      const length = Math.max(...distances) - Math.min(...distances);
      if (length > 0) text += `, ${length.toFixed(1)} m, ${((bytes / 1e6) / (length / 1000)).toFixed(2)} MB/km`;
    }
    after.textContent = text;
    after.hidden = false;
  }

  // -- selecting: nothing moves until the server has answered with the keyframe's panel -----
  async function select(kf, extend) {
    if (Number.isNaN(kf) || kf < 0 || kf >= count) return;
    const [lo, hi] = [Math.min(anchor, kf), Math.max(anchor, kf)];
    const wanted = extend ? Array.from({ length: hi - lo + 1 }, (_, i) => lo + i) : [kf];
    target = kf;
    const ticket = ++asked;
    let response;
    try {
      response = await fetch(`/keyframe?name=${encodeURIComponent(route)}&kf=${kf}`);
    } catch (err) {
      if (ticket === asked) target = current;
      showMessage(GONE, true);
      return;
    }
    if (ticket !== asked) return; // the trainer has moved on
    if (!response.ok) {
      target = current;
      showMessage(await errorOf(response), true);
      return;
    }
    const html = await response.text();
    if (ticket !== asked) return;
    if (!extend) anchor = kf;
    selection = wanted;
    current = kf;
    part = Math.floor(kf / PART);
    panel.innerHTML = html; // rendered and escaped by the server
    bindPanel();
    highlight();
    stripTo(kf);
    preview();
    history.replaceState(null, "", routeUrl(route, kf));
  }

  async function errorOf(response) {
    try {
      return (await response.json()).error;
    } catch (err) {
      return `the review server answered ${response.status} without a message`;
    }
  }

  async function post(action, body, landOn) {
    let response;
    try {
      response = await fetch(`/edit/${action}`, {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-GuideNav-Token": token },
        body: JSON.stringify({ route, revision, ...body }),
      });
    } catch (err) {
      showMessage(GONE, true);
      return;
    }
    if (!response.ok) {
      showMessage(await errorOf(response), true); // the page stays as it is: reload to see changes
      return;
    }
    const done = await response.json();
    sessionStorage.setItem("guidenav-message", done.message);
    window.location.assign(routeUrl(done.route, landOn ?? done.index));
  }

  // the selection when it holds the keyframe shown, else the keyframe shown: never one unseen
  const toDrop = () => (selection.includes(shown()) ? selection : [shown()]);

  function bindPanel() {
    panel.querySelectorAll("img.neighbour").forEach((img) =>
      img.addEventListener("click", () => select(parseInt(img.dataset.kf, 10), false)));
    const dropButton = document.getElementById("drop");
    if (dropButton) dropButton.addEventListener("click", () => post("drop", { indices: toDrop() }, null));
    const markButton = document.getElementById("mark");
    if (markButton) {
      markButton.addEventListener("click", () => post("mark", {
        index: shown(),
        landmark: document.getElementById("landmark-type").value,
        note: document.getElementById("landmark-note").value,
      }, null));
    }
    panel.querySelectorAll("button.unmark").forEach((button) =>
      button.addEventListener("click", () =>
        post("unmark", { index: shown(), position: parseInt(button.dataset.position, 10) }, null)));
  }

  function nearest(points, x, y, offset) {
    let best = 0;
    points.forEach((p, n) => {
      if (Math.hypot(p[0] - x, p[1] - y) < Math.hypot(points[best][0] - x, points[best][1] - y)) best = n;
    });
    return offset + best;
  }
  const inDrawing = (svg, event) => {
    const point = new DOMPoint(event.clientX, event.clientY).matrixTransform(svg.getScreenCTM().inverse());
    return [point.x, point.y];
  };

  map.addEventListener("click", (event) => {
    const dot = event.target.closest("circle.kf");
    if (dot) select(parseInt(dot.dataset.kf, 10), event.shiftKey);
  });
  overview.addEventListener("click", (event) => {
    const [x, y] = inDrawing(overview, event);
    select(nearest(overviewPoints, x, y, 0), event.shiftKey);
  });
  document.getElementById("part-earlier").addEventListener("click", () => { part = Math.max(part - 1, 0); highlight(); });
  document.getElementById("part-later").addEventListener("click", () => {
    part = Math.min(part + 1, Math.floor((count - 1) / PART));
    highlight();
  });
  const undoButton = document.getElementById("undo");
  if (undoButton) undoButton.addEventListener("click", () => post("undo", {}, null));
  const renameButton = document.getElementById("rename");
  if (renameButton) {
    const rename = () => post("rename", { new_name: document.getElementById("new-name").value }, current);
    renameButton.addEventListener("click", rename);
    document.getElementById("new-name").addEventListener("keydown", (event) => {
      if (event.key === "Enter") rename();
    });
  }
  const STEPS = { ArrowRight: 1, ArrowDown: 1, ArrowLeft: -1, ArrowUp: -1, PageDown: 10, PageUp: -10 };
  document.addEventListener("keydown", (event) => {
    const focused = document.activeElement;
    if (["INPUT", "SELECT", "TEXTAREA"].includes(focused.tagName)) return;
    if (event.key in STEPS) {
      event.preventDefault();
      select(Math.min(Math.max(target + STEPS[event.key], 0), count - 1), event.shiftKey);
    } else if ((event.key === "Home" || event.key === "End") && focused === map) {
      event.preventDefault();
      select(event.key === "Home" ? 0 : count - 1, event.shiftKey);
    } else if (event.key === "Enter" && focused === map) {
      event.preventDefault();
      document.getElementById("keyframe-title").focus();
    } else if ((event.key === "Delete" || event.key === "Backspace") && focused === map && document.getElementById("drop")) {
      event.preventDefault();
      const indices = toDrop();
      const what = indices.length > 1
        ? `the ${indices.length} selected keyframes (${indices[0]}..${indices[indices.length - 1]})`
        : `keyframe ${indices[0]}`;
      if (window.confirm(`Drop ${what} from route ${route}? Undo can bring it back.`)) post("drop", { indices }, null);
    }
  });

  // -- the findings: measured by the server apart from the page, asked for until they are there --
  const findingsBox = document.getElementById("suggestions-box");
  async function refreshPanel() {
    // The panel's verdict and figures, once more measured than the panel shown (the rest of the
    // panel stays, with whatever is typed in it).
    const old = panel.querySelector(".keyframe");
    if (old.dataset.findings === "route") return;
    const kf = shown();
    let response;
    try {
      response = await fetch(`/keyframe?name=${encodeURIComponent(route)}&kf=${kf}`);
    } catch (err) {
      showMessage(GONE, true);
      return;
    }
    if (!response.ok) {
      showMessage(await errorOf(response), true);
      return;
    }
    const fresh = document.createElement("template");
    fresh.innerHTML = await response.text(); // rendered and escaped by the server
    const now = panel.querySelector(".keyframe");
    if (shown() !== kf || now.dataset.findings === "route") return; // another panel came meanwhile
    now.dataset.findings = fresh.content.querySelector(".keyframe").dataset.findings;
    now.querySelector("#verdict").replaceWith(fresh.content.querySelector("#verdict"));
    const figures = fresh.content.querySelector("details.figures");
    figures.open = now.querySelector("details.figures").open;
    now.querySelector("details.figures").replaceWith(figures);
  }

  function findingsFailed(text) {
    const failed = document.createElement("p");
    failed.id = "suggestions-error";
    failed.className = "error";
    failed.textContent = `The suggestions could not be made: ${text}`;
    findingsBox.replaceChildren(failed);
    findingsBox.setAttribute("aria-busy", "false");
    showMessage(text, true);
  }

  function showFindings(found) {
    data.flags = found.flags;
    document.getElementById("suggestions-count").textContent = `(${found.suggestions.length} keyframe(s) worth a look)`;
    if (found.suggestions.length) {
      const list = document.createElement("ul");
      list.id = "suggestions";
      found.suggestions.forEach((s) => {
        const link = document.createElement("a");
        link.href = routeUrl(route, s.index);
        link.className = "suggestion";
        link.dataset.kf = s.index;
        link.title = s.reasons.join("; ");
        link.textContent = `Keyframe ${s.index}`;
        link.addEventListener("click", (event) => {
          event.preventDefault();
          select(s.index, false);
        });
        const item = document.createElement("li");
        item.append(link, `: ${s.flags.join(", ")}`);
        list.appendChild(item);
      });
      findingsBox.replaceChildren(list);
    } else {
      const none = document.createElement("p");
      none.id = "suggestions-none";
      none.textContent = "Nothing flagged: every keyframe is as sharp, as well exposed and as distinct as the route's typical one.";
      findingsBox.replaceChildren(none);
    }
    findingsBox.setAttribute("aria-busy", "false");
    drawOverview();
    drawnPart = -1; // the part is drawn again, with its flagged rings
    highlight();
    track.querySelectorAll("img").forEach((img) => {
      const kf = parseInt(img.dataset.kf, 10);
      img.classList.toggle("flagged", Boolean(data.flags[kf]));
      img.alt = describe(kf);
    });
    refreshPanel();
  }

  async function loadFindings() {
    let response;
    try {
      response = await fetch(`/findings?name=${encodeURIComponent(route)}&revision=${encodeURIComponent(revision)}`);
    } catch (err) {
      findingsFailed(GONE);
      return;
    }
    if (!response.ok) {
      findingsFailed(await errorOf(response));
      return;
    }
    const found = await response.json();
    if (found.ready) showFindings(found);
    else setTimeout(loadFindings, 500);
  }

  drawOverview();
  bindPanel();
  highlight();
  stripTo(current);
  preview();
  refreshPanel();
  loadFindings();
})();
