// Tab 1: pick or drop a photo, optionally drag a box around one hand, choose the side, run
// /reconstruct, and show every hand found: the shared overlay with each hand's keypoints, a
// card per hand (side, scores, box, texture), the selected hand's (or all) 3D mesh, and the
// timings. Without a box the page asks for hands=all (the service's detector finds them);
// with one it asks for that hand alone (hands=one), and the single object it gets back is
// rendered as a one-hand list, so both answers take one code path.
// The hand box is kept in image pixels (x1, y1, x2, y2), the API's unit, whatever size the
// photo is drawn at.

import { asHandList, pngDataUrl, reconstruct } from "./api.js";
import { fillTimings, hideError, hideImage, showError, showImage } from "./ui.js";
import { MeshViewer } from "./viewer.js";

// OpenPose hand skeleton: wrist (0), then thumb, index, middle, ring, pinky, 4 joints each.
const SKELETON = [0, 1, 5, 9, 13, 17].flatMap((base, finger) =>
  finger === 0
    ? []
    : [[0, base], [base, base + 1], [base + 1, base + 2], [base + 2, base + 3]],
);
const MIN_BOX_PX = 4; // a shorter drag is a click: it clears the box
const MAX_PREVIEW_PX = 1600; // the photo canvas is drawn at most this wide/high
const SVG_NS = "http://www.w3.org/2000/svg";

const $ = (id) => document.getElementById(id);

/** "0.97", or `none` for a null/absent score. */
function score(x, none = "—") {
  return typeof x === "number" ? x.toFixed(2) : none;
}

function boxText(bbox) {
  return bbox ? bbox.map((x) => Math.round(x)).join(", ") : "?";
}

/** Rows describing one hand: [label, value, data-field]. */
function handRows(hand) {
  return [
    ["side", hand.side, "side"],
    ["presence", score(hand.presence), "presence"],
    ["handedness score", score(hand.handedness_score), "handedness_score"],
    ["detection score", score(hand.detection_score, "— (box given)"), "detection_score"],
    ["hand box", boxText(hand.bbox), "bbox"],
  ];
}

function fillRows(tbody, rows) {
  tbody.replaceChildren(
    ...rows.map(([k, v, field]) => {
      const tr = document.createElement("tr");
      const a = document.createElement("th");
      a.textContent = k;
      const b = document.createElement("td");
      b.textContent = v;
      if (field) b.dataset.field = field;
      tr.append(a, b);
      return tr;
    }),
  );
}

function fillSummary(tbody, hand) {
  fillRows(tbody, [
    ...handRows(hand),
    ["image", hand.image_size ? hand.image_size.join(" × ") + " px" : "?"],
    ["mesh", `${hand.vertices.length} vertices, ${hand.faces.length} faces`],
    ["camera z", hand.camera?.translation ? `${hand.camera.translation[2].toFixed(3)} m` : "?"],
  ]);
}

/** One hand's 21 keypoints as an SVG group: skeleton lines and a dot per joint. */
function skeletonGroup(points, className, r) {
  const g = document.createElementNS(SVG_NS, "g");
  g.setAttribute("class", `kp ${className}`);
  for (const [a, b] of SKELETON) {
    if (!points[a] || !points[b]) continue;
    const line = document.createElementNS(SVG_NS, "line");
    line.setAttribute("x1", points[a][0]);
    line.setAttribute("y1", points[a][1]);
    line.setAttribute("x2", points[b][0]);
    line.setAttribute("y2", points[b][1]);
    g.append(line);
  }
  for (const [x, y] of points) {
    const dot = document.createElementNS(SVG_NS, "circle");
    dot.setAttribute("cx", x);
    dot.setAttribute("cy", y);
    dot.setAttribute("r", r);
    g.append(dot);
  }
  return g;
}

/**
 * The layer over the overlay, in image pixels: per hand its numbered box, its mesh's
 * projected keypoints (`keypoints_2d`) and the landmark network's (`landmarks_2d`). The
 * keypoint groups are drawn only while the svg has the class `with-keypoints`.
 */
function drawHands(svg, imageSize, hands) {
  const [w, h] = imageSize;
  svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
  const r = Math.max(w, h) / 200;
  svg.replaceChildren(
    ...hands.map((hand, i) => {
      const g = document.createElementNS(SVG_NS, "g");
      g.setAttribute("class", "hand");
      g.dataset.hand = String(i);
      if (hand.bbox) {
        const [x1, y1, x2, y2] = hand.bbox;
        const rect = document.createElementNS(SVG_NS, "rect");
        rect.setAttribute("class", "hand-box");
        rect.setAttribute("x", x1);
        rect.setAttribute("y", y1);
        rect.setAttribute("width", x2 - x1);
        rect.setAttribute("height", y2 - y1);
        const label = document.createElementNS(SVG_NS, "text");
        label.setAttribute("class", "hand-label");
        label.setAttribute("x", x1 + r);
        label.setAttribute("y", Math.max(y1 - r, 4 * r)); // inside the photo at its top edge
        label.setAttribute("font-size", 4 * r);
        label.textContent = String(i + 1);
        g.append(rect, label);
      }
      g.append(skeletonGroup(hand.keypoints_2d || [], "mesh", r));
      if (hand.landmarks_2d) g.append(skeletonGroup(hand.landmarks_2d, "landmarks", r * 0.8));
      return g;
    }),
  );
}

/** A card (listbox option) for one hand: its texture, side and scores. */
function handCard(hand, i, textureUrl) {
  const li = document.createElement("li");
  li.className = "hand-card";
  li.setAttribute("role", "option");
  li.setAttribute("aria-selected", "false");
  li.tabIndex = 0;
  li.dataset.hand = String(i);
  const title = document.createElement("h3");
  title.textContent = `Hand ${i + 1}: ${hand.side}`;
  li.append(title);
  if (textureUrl) {
    const img = document.createElement("img");
    img.className = "hand-texture pixelated";
    img.alt = `Hand ${i + 1}'s UV texture`;
    img.src = textureUrl;
    li.append(img);
  }
  const table = document.createElement("table");
  table.className = "kv";
  table.append(document.createElement("tbody"));
  fillRows(table.tBodies[0], handRows(hand));
  li.append(table);
  return li;
}

function stem(name) {
  return (name || "hand").replace(/\.[^.]*$/, "") || "hand";
}

/**
 * Wire up the Reconstruct tab.
 * @param {{onTexture: (url: string) => void}} hooks onTexture gets the selected hand's UV
 *   texture (each new result's first hand, then whichever hand is clicked)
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

  const handList = $("hands");
  const showAll = $("show-all-hands");

  const state = {
    file: null,
    photo: null,
    photoUrl: null,
    bbox: null,
    drag: null,
    busy: false,
    // The last answer: {request, hands, textures} (textures: a data URL or null per hand).
    shown: null,
    selected: 0,
  };
  // idle | running | done | error; `hands` is how many hands the last answer had (tests).
  const setState = (s) => (panel.dataset.state = s);
  setState("idle");

  const side = () => $("side").value;

  /** What Run and Download GLB send: a drawn box asks for its hand alone. */
  const currentRequest = () => ({
    image: state.file,
    bbox: state.bbox,
    side: side(),
    hands: state.bbox ? "one" : "all",
  });

  function bboxText() {
    $("bbox-text").textContent = state.bbox
      ? `Hand box: ${boxText(state.bbox)} (x1, y1, x2, y2 in pixels; only this hand is reconstructed)`
      : state.photo
        ? "Hand box: none, the detector finds every hand (drag on the photo to box one hand)"
        : "Hand box: none, the detector finds every hand";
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
      status.textContent = `${img.naturalWidth} × ${img.naturalHeight} px. Press Run to find every hand, or draw a box around one first.`;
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

  /** Show hand `index` of the last answer: card, keypoint layer, texture, result, viewer. */
  async function select(index) {
    const shown = state.shown;
    if (!shown || !shown.hands[index]) return;
    state.selected = index;
    for (const card of handList.children) {
      card.setAttribute("aria-selected", String(card.dataset.hand === String(index)));
    }
    for (const g of $("keypoints").querySelectorAll("g.hand")) {
      g.classList.toggle("selected", g.dataset.hand === String(index));
    }
    const hand = shown.hands[index];
    const label = shown.hands.length > 1 ? `hand ${index + 1} of ${shown.hands.length}` : "";
    $("texture-hand").textContent = label;
    $("summary-hand").textContent = label;
    fillSummary($("summary").tBodies[0], hand);
    viewer.select(index, showAll.checked);
    viewerHint();
    const textureUrl = shown.textures[index];
    if (textureUrl) {
      onTexture(textureUrl);
      await showImage($("texture"), $("texture-placeholder"), textureUrl);
    } else {
      hideImage($("texture"), $("texture-placeholder"));
    }
  }

  function viewerHint() {
    const n = state.shown ? state.shown.hands.length : 0;
    $("viewer-hand").textContent =
      n === 0 ? "" : showAll.checked && n > 1 ? `all ${n} hands` : `hand ${state.selected + 1} of ${n}`;
  }

  function showKeypointLayer() {
    const hasHands = Boolean(state.shown?.hands.length) && !$("overlay").hidden;
    const withKeypoints = $("show-keypoints").checked;
    $("keypoints-layer").hidden = !hasHands;
    $("keypoints").classList.toggle("with-keypoints", withKeypoints);
    $("keypoints-legend").hidden = !hasHands;
    for (const li of $("keypoints-legend").querySelectorAll(".kp-only")) li.hidden = !withKeypoints;
  }

  /** Render one answer (already a hand list) for `request`. */
  async function render(request, answer, roundTrip) {
    const hands = answer.hands;
    const textures = hands.map((h) => (h.texture_png ? pngDataUrl(h.texture_png) : null));
    state.shown = { request, hands, textures };
    state.selected = 0;
    panel.dataset.hands = String(hands.length);

    if (answer.overlay_png) {
      await showImage($("overlay"), $("overlay-placeholder"), pngDataUrl(answer.overlay_png));
    } else {
      hideImage($("overlay"), $("overlay-placeholder"));
    }
    drawHands($("keypoints"), answer.image_size, hands);
    showKeypointLayer();

    handList.replaceChildren(...hands.map((hand, i) => handCard(hand, i, textures[i])));
    $("hands-placeholder").hidden = true;
    $("no-hands").hidden = hands.length > 0;
    $("hands-count").textContent = hands.length
      ? `${hands.length} found${request.bbox ? " in the drawn box" : ""}`
      : "";
    showAll.disabled = hands.length < 2;
    fillTimings($("timings").tBodies[0], answer.timings_ms, { "round trip (browser)": roundTrip });

    if (!hands.length) {
      viewer.clear();
      $("reset-view").disabled = true;
      hideImage($("texture"), $("texture-placeholder"));
      $("summary").tBodies[0].replaceChildren();
      $("texture-hand").textContent = "";
      $("summary-hand").textContent = "";
      viewerHint();
      return;
    }
    try {
      await viewer.show(hands.map((mesh, i) => ({ mesh, textureUrl: textures[i] })));
      $("reset-view").disabled = false;
    } catch (err) {
      showError(errorBox, err);
    }
    await select(0);
  }

  async function run() {
    if (!state.file || state.busy) return;
    state.busy = true;
    refreshButtons();
    hideError(errorBox);
    setState("running");
    status.textContent = "Reconstructing…";
    const t0 = performance.now();
    try {
      const request = currentRequest();
      const answer = asHandList(await reconstruct(request));
      const roundTrip = performance.now() - t0;
      await render(request, answer, roundTrip);
      const n = answer.hands.length;
      status.textContent = n
        ? `Done in ${roundTrip.toFixed(0)} ms: ${n} hand${n === 1 ? "" : "s"}.`
        : `No hand found (${roundTrip.toFixed(0)} ms).`;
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

  /** The GLB's file name: photo_right.glb for one hand of a known side, photo_hands.glb for all. */
  function glbName(request) {
    if (request.hands === "all") return `${stem(request.image.name)}_hands.glb`;
    let hand = request.side === "auto" ? "hand" : request.side;
    const last = state.shown?.request;
    const same =
      last &&
      last.image === request.image &&
      last.side === request.side &&
      String(last.bbox) === String(request.bbox);
    if (same && state.shown.hands.length === 1) hand = state.shown.hands[0].side;
    return `${stem(request.image.name)}_${hand}.glb`;
  }

  async function downloadGlb() {
    if (!state.file || state.busy) return;
    state.busy = true;
    refreshButtons();
    hideError(errorBox);
    status.textContent = "Building the GLB…";
    try {
      const request = currentRequest();
      const blob = await reconstruct({ ...request, format: "glb" });
      const name = glbName(request);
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

  handList.addEventListener("click", (e) => {
    const card = e.target.closest(".hand-card");
    if (card) select(Number(card.dataset.hand));
  });
  handList.addEventListener("keydown", (e) => {
    const card = e.target.closest(".hand-card");
    if (!card) return;
    const i = Number(card.dataset.hand);
    const step = { ArrowDown: 1, ArrowRight: 1, ArrowUp: -1, ArrowLeft: -1 }[e.key];
    if (e.key === "Enter" || e.key === " ") {
      e.preventDefault();
      select(i);
    } else if (step) {
      const next = handList.children[i + step];
      if (next) {
        e.preventDefault();
        next.focus();
        select(i + step);
      }
    }
  });
  showAll.addEventListener("change", () => {
    viewer.select(state.selected, showAll.checked);
    viewerHint();
  });
  runButton.addEventListener("click", run);
  glbButton.addEventListener("click", downloadGlb);
  $("reset-view").addEventListener("click", () => viewer.resetView());
  $("show-wireframe").addEventListener("change", (e) => viewer.setWireframe(e.target.checked));
  $("show-keypoints").addEventListener("change", showKeypointLayer);

  return { viewer };
}
