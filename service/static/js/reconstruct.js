// Tab 1: pick or drop a photo, optionally drag the hand box, choose the side, run
// /reconstruct, and show the overlay, the UV texture, the 3D mesh and the timings.
// The hand box is kept in image pixels (x1, y1, x2, y2), the API's unit, whatever size the
// photo is drawn at.

import { pngDataUrl, reconstruct } from "./api.js";
import { fillTimings, hideError, showError, showImage } from "./ui.js";
import { MeshViewer } from "./viewer.js";

// OpenPose hand skeleton: wrist (0), then thumb, index, middle, ring, pinky, 4 joints each.
const SKELETON = [0, 1, 5, 9, 13, 17].flatMap((base, finger) =>
  finger === 0
    ? []
    : [[0, base], [base, base + 1], [base + 1, base + 2], [base + 2, base + 3]],
);
const MIN_BOX_PX = 4; // a shorter drag is a click: it clears the box
const MAX_PREVIEW_PX = 1600; // the photo canvas is drawn at most this wide/high

const $ = (id) => document.getElementById(id);

function fillSummary(tbody, result) {
  const rows = [
    ["side", result.side],
    ["image", result.image_size ? result.image_size.join(" × ") + " px" : "?"],
    ["hand box", result.bbox ? result.bbox.map((x) => Math.round(x)).join(", ") : "?"],
    ["mesh", `${result.vertices.length} vertices, ${result.faces.length} faces`],
    ["camera z", result.camera?.translation ? `${result.camera.translation[2].toFixed(3)} m` : "?"],
  ];
  tbody.replaceChildren(
    ...rows.map(([k, v]) => {
      const tr = document.createElement("tr");
      const a = document.createElement("th");
      a.textContent = k;
      const b = document.createElement("td");
      b.textContent = v;
      tr.append(a, b);
      return tr;
    }),
  );
}

function drawKeypoints(svg, result) {
  const [w, h] = result.image_size;
  svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
  const ns = "http://www.w3.org/2000/svg";
  const k = result.keypoints_2d || [];
  const nodes = [];
  for (const [a, b] of SKELETON) {
    if (!k[a] || !k[b]) continue;
    const line = document.createElementNS(ns, "line");
    line.setAttribute("x1", k[a][0]);
    line.setAttribute("y1", k[a][1]);
    line.setAttribute("x2", k[b][0]);
    line.setAttribute("y2", k[b][1]);
    nodes.push(line);
  }
  const r = Math.max(w, h) / 200;
  for (const [x, y] of k) {
    const dot = document.createElementNS(ns, "circle");
    dot.setAttribute("cx", x);
    dot.setAttribute("cy", y);
    dot.setAttribute("r", r);
    nodes.push(dot);
  }
  svg.replaceChildren(...nodes);
}

function stem(name) {
  return (name || "hand").replace(/\.[^.]*$/, "") || "hand";
}

/**
 * Wire up the Reconstruct tab.
 * @param {{onTexture: (url: string) => void}} hooks onTexture gets each new UV texture
 * @returns {{viewer: MeshViewer}}
 */
export function setupReconstruct({ onTexture }) {
  const panel = $("panel-reconstruct");
  const input = $("image-input");
  const dropZone = $("drop-zone");
  const canvas = $("photo-canvas");
  const ctx = canvas.getContext("2d");
  const runButton = $("run");
  const glbButton = $("download-glb");
  const clearBox = $("clear-bbox");
  const status = $("status");
  const errorBox = $("error");
  const viewer = new MeshViewer($("viewer"));

  const state = { file: null, photo: null, photoUrl: null, bbox: null, drag: null, busy: false };
  const setState = (s) => (panel.dataset.state = s); // idle | running | done | error (tests)
  setState("idle");

  const side = () => document.querySelector('input[name="side"]:checked').value;

  function bboxText() {
    $("bbox-text").textContent = state.bbox
      ? `Hand box: ${state.bbox.map((x) => Math.round(x)).join(", ")} (x1, y1, x2, y2 in pixels)`
      : state.photo
        ? "Hand box: whole image (drag on the photo to draw one)"
        : "Hand box: whole image";
    clearBox.disabled = !state.bbox;
  }

  function drawPhoto() {
    if (!state.photo) return;
    ctx.drawImage(state.photo, 0, 0, canvas.width, canvas.height);
    const box = state.drag?.box || state.bbox;
    if (!box) return;
    const s = canvas.width / state.photo.naturalWidth;
    const [x1, y1, x2, y2] = box.map((v) => v * s);
    ctx.save();
    ctx.fillStyle = "rgba(0, 0, 0, 0.45)";
    ctx.beginPath();
    ctx.rect(0, 0, canvas.width, canvas.height);
    ctx.rect(x1, y1, x2 - x1, y2 - y1);
    ctx.fill("evenodd");
    ctx.strokeStyle = "#f97316";
    ctx.lineWidth = Math.max(2, canvas.width / 300);
    ctx.strokeRect(x1, y1, x2 - x1, y2 - y1);
    ctx.restore();
  }

  function refreshButtons() {
    runButton.disabled = !state.file || state.busy;
    glbButton.disabled = !state.file || state.busy;
  }

  async function choose(file) {
    if (!file) return;
    state.file = file;
    state.bbox = null;
    state.photo = null;
    hideError(errorBox);
    $("drop-hint").textContent = `${file.name} (${(file.size / 1024).toFixed(0)} KB): drop or click to change`;
    if (state.photoUrl) URL.revokeObjectURL(state.photoUrl);
    const url = URL.createObjectURL(file);
    state.photoUrl = url;
    const img = new Image();
    try {
      img.src = url;
      await img.decode();
      state.photo = img;
      const scale = Math.min(1, MAX_PREVIEW_PX / Math.max(img.naturalWidth, img.naturalHeight));
      canvas.width = Math.round(img.naturalWidth * scale);
      canvas.height = Math.round(img.naturalHeight * scale);
      $("photo-stage").hidden = false;
      drawPhoto();
      status.textContent = `${img.naturalWidth} × ${img.naturalHeight} px. Draw a hand box or press Run.`;
    } catch {
      // Not an image the browser can decode: the service will say what is wrong with it.
      $("photo-stage").hidden = true;
      status.textContent = "The browser cannot preview this file; Run sends it to the service as it is.";
    }
    bboxText();
    refreshButtons();
  }

  input.addEventListener("change", () => choose(input.files[0]));
  for (const type of ["dragenter", "dragover"]) {
    dropZone.addEventListener(type, (e) => {
      e.preventDefault();
      dropZone.classList.add("dragover");
    });
  }
  for (const type of ["dragleave", "drop"]) {
    dropZone.addEventListener(type, () => dropZone.classList.remove("dragover"));
  }
  dropZone.addEventListener("drop", (e) => {
    e.preventDefault();
    choose(e.dataTransfer.files[0]);
  });
  dropZone.addEventListener("keydown", (e) => {
    if (e.key === "Enter" || e.key === " ") input.click();
  });

  // Hand box: drag on the photo; coordinates converted to image pixels.
  function imagePoint(e) {
    const rect = canvas.getBoundingClientRect();
    const w = state.photo.naturalWidth;
    const h = state.photo.naturalHeight;
    const x = ((e.clientX - rect.left) / rect.width) * w;
    const y = ((e.clientY - rect.top) / rect.height) * h;
    return [Math.min(w, Math.max(0, x)), Math.min(h, Math.max(0, y))];
  }
  canvas.addEventListener("pointerdown", (e) => {
    if (!state.photo) return;
    canvas.setPointerCapture(e.pointerId);
    state.drag = { start: imagePoint(e), box: null };
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!state.drag) return;
    const [ax, ay] = state.drag.start;
    const [bx, by] = imagePoint(e);
    state.drag.box = [Math.min(ax, bx), Math.min(ay, by), Math.max(ax, bx), Math.max(ay, by)];
    drawPhoto();
  });
  canvas.addEventListener("pointerup", () => {
    if (!state.drag) return;
    const box = state.drag.box;
    state.drag = null;
    const big = box && box[2] - box[0] >= MIN_BOX_PX && box[3] - box[1] >= MIN_BOX_PX;
    state.bbox = big ? box : null;
    drawPhoto();
    bboxText();
  });
  clearBox.addEventListener("click", () => {
    state.bbox = null;
    drawPhoto();
    bboxText();
  });

  async function run() {
    if (!state.file || state.busy) return;
    state.busy = true;
    refreshButtons();
    hideError(errorBox);
    setState("running");
    status.textContent = "Reconstructing…";
    const t0 = performance.now();
    try {
      const result = await reconstruct({ image: state.file, bbox: state.bbox, side: side() });
      const roundTrip = performance.now() - t0;
      const textureUrl = result.texture_png ? pngDataUrl(result.texture_png) : null;
      if (result.overlay_png) {
        await showImage($("overlay"), $("overlay-placeholder"), pngDataUrl(result.overlay_png));
        drawKeypoints($("keypoints"), result);
        $("keypoints-layer").hidden = !$("show-keypoints").checked;
      }
      if (textureUrl) {
        await showImage($("texture"), $("texture-placeholder"), textureUrl);
        onTexture(textureUrl);
      }
      fillSummary($("summary").tBodies[0], result);
      fillTimings($("timings").tBodies[0], result.timings_ms, { "round trip (browser)": roundTrip });
      try {
        await viewer.show(result, textureUrl);
        $("reset-view").disabled = false;
      } catch (err) {
        showError(errorBox, err);
      }
      status.textContent = `Done in ${roundTrip.toFixed(0)} ms.`;
      setState("done");
    } catch (err) {
      showError(errorBox, err);
      status.textContent = "";
      setState("error");
    } finally {
      state.busy = false;
      refreshButtons();
    }
  }

  async function downloadGlb() {
    if (!state.file || state.busy) return;
    state.busy = true;
    refreshButtons();
    hideError(errorBox);
    status.textContent = "Building the GLB…";
    try {
      const blob = await reconstruct({
        image: state.file,
        bbox: state.bbox,
        side: side(),
        format: "glb",
      });
      const name = `${stem(state.file.name)}_${side()}.glb`;
      const url = URL.createObjectURL(blob);
      const a = document.createElement("a");
      a.href = url;
      a.download = name;
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10_000);
      status.textContent = `Downloaded ${name} (${(blob.size / 1024).toFixed(0)} KB).`;
    } catch (err) {
      showError(errorBox, err);
      status.textContent = "";
    } finally {
      state.busy = false;
      refreshButtons();
    }
  }

  runButton.addEventListener("click", run);
  glbButton.addEventListener("click", downloadGlb);
  $("reset-view").addEventListener("click", () => viewer.resetView());
  $("show-wireframe").addEventListener("change", (e) => viewer.setWireframe(e.target.checked));
  $("show-keypoints").addEventListener("change", (e) => {
    $("keypoints-layer").hidden = !e.target.checked || $("overlay").hidden;
  });

  return { viewer };
}
