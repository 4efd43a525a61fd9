// GuideNav route review: selection, keyboard stepping and edits. Plain JavaScript, no
// libraries. The server renders every view; this file only asks for them and posts edits.
"use strict";
(() => {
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
  const sizes = JSON.parse(document.getElementById("route-sizes").textContent);
  const panel = document.getElementById("keyframe-panel");
  let current = parseInt(section.dataset.selected, 10);
  let anchor = current;
  let selection = [current];
  let asked = 0; // the newest keyframe panel asked for: older answers are dropped
  const shown = () => parseInt(panel.querySelector(".keyframe").dataset.kf, 10); // the panel's own

  const routeUrl = (name, kf) => `/route?name=${encodeURIComponent(name)}&kf=${kf}`;

  function highlight(elements) {
    elements.forEach((el) => {
      const kf = parseInt(el.dataset.kf, 10);
      el.classList.toggle("selected", selection.includes(kf));
      el.classList.toggle("current", kf === current);
    });
  }

  function preview() {
    // What the route would be after dropping the selection: the page's "after the edits".
    const after = document.getElementById("after");
    const dropButton = document.getElementById("drop");
    if (dropButton) {
      dropButton.textContent = selection.length > 1
        ? `Drop the ${selection.length} selected keyframes (${selection[0]}..${selection[selection.length - 1]})`
        : `Drop keyframe ${current}`;
    }
    const keep = sizes.filter((_, i) => !selection.includes(i));
    if (!keep.length) {
      after.textContent = "Dropping every keyframe is refused: teach the route again instead.";
      after.hidden = false;
      return;
    }
    const bytes = keep.reduce((sum, k) => sum + k.bytes, 0);
    const distances = keep.map((k) => k.distance_m);
    const length = Math.max(...distances) - Math.min(...distances);
    let text = `Dropping ${selection.length === 1 ? `keyframe ${current}` : `${selection.length} keyframes`} `
      + `would leave ${keep.length} keyframes, ${(bytes / 1e6).toFixed(2)} MB`;
    if (hasOdometry && length > 0) {
      text += `, ${length.toFixed(1)} m, ${((bytes / 1e6) / (length / 1000)).toFixed(2)} MB/km`;
    }
    after.textContent = text;
    after.hidden = false;
  }

  async function select(kf, extend) {
    if (Number.isNaN(kf) || kf < 0 || kf >= count) return;
    if (extend) {
      const [lo, hi] = [Math.min(anchor, kf), Math.max(anchor, kf)];
      selection = Array.from({ length: hi - lo + 1 }, (_, i) => lo + i);
    } else {
      anchor = kf;
      selection = [kf];
    }
    current = kf;
    highlight(document.querySelectorAll("circle.kf, #strip img"));
    const thumb = document.querySelector(`#strip img[data-kf="${kf}"]`);
    if (thumb) thumb.scrollIntoView({ block: "nearest", inline: "center" });
    history.replaceState(null, "", routeUrl(route, kf));
    const ticket = ++asked;
    const response = await fetch(`/keyframe?name=${encodeURIComponent(route)}&kf=${kf}`);
    if (!response.ok) {
      showMessage((await response.json()).error, true);
      return;
    }
    const html = await response.text();
    if (ticket !== asked) return; // the trainer has moved on
    panel.innerHTML = html; // rendered and escaped by the server
    bindPanel();
    preview();
  }

  async function post(action, body, landOn) {
    const response = await fetch(`/edit/${action}`, {
      method: "POST",
      headers: { "Content-Type": "application/json", "X-GuideNav-Token": token },
      body: JSON.stringify({ route, revision, ...body }),
    });
    let data;
    try {
      data = await response.json();
    } catch (err) {
      showMessage(`the server answered ${response.status} without a message`, true);
      return;
    }
    if (!response.ok) {
      showMessage(data.error, true);
      return;
    }
    sessionStorage.setItem("guidenav-message", data.message);
    window.location.assign(routeUrl(data.route, landOn ?? data.index));
  }

  function bindPanel() {
    panel.querySelectorAll("img.neighbour").forEach((img) =>
      img.addEventListener("click", () => select(parseInt(img.dataset.kf, 10), false)));
    const dropButton = document.getElementById("drop");
    if (dropButton) {
      // the selection when it holds the keyframe shown, else the keyframe shown: never one unseen
      dropButton.addEventListener("click", () =>
        post("drop", { indices: selection.includes(shown()) ? selection : [shown()] }, null));
    }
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

  document.querySelectorAll("circle.kf, #strip img").forEach((el) =>
    el.addEventListener("click", (event) => select(parseInt(el.dataset.kf, 10), event.shiftKey)));
  document.querySelectorAll("a.suggestion").forEach((link) =>
    link.addEventListener("click", (event) => {
      event.preventDefault();
      select(parseInt(link.dataset.kf, 10), false);
    }));
  const undoButton = document.getElementById("undo");
  if (undoButton) undoButton.addEventListener("click", () => post("undo", {}, null));
  const renameButton = document.getElementById("rename");
  if (renameButton) {
    renameButton.addEventListener("click", () =>
      post("rename", { new_name: document.getElementById("new-name").value }, current));
  }
  document.addEventListener("keydown", (event) => {
    if (["INPUT", "SELECT", "TEXTAREA"].includes(document.activeElement.tagName)) return;
    if (event.key === "ArrowRight" || event.key === "ArrowDown") {
      event.preventDefault();
      select(Math.min(current + 1, count - 1), event.shiftKey);
    } else if (event.key === "ArrowLeft" || event.key === "ArrowUp") {
      event.preventDefault();
      select(Math.max(current - 1, 0), event.shiftKey);
    }
  });
  bindPanel();
  highlight(document.querySelectorAll("circle.kf, #strip img"));
  preview();
})();
