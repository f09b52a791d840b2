// Tab 2: sparse (uv, rgb) samples -> /complete-texture -> a full UV texture.
// Samples come either from texels brushed on a texture (the last reconstruction's, or any
// image loaded here, drawn at the API's 224 x 224) or from an uploaded .json file
// {uv, rgb[, rgb_range]}, which is sent as it is so that the API judges it.

import { completeTexture, pngDataUrl } from "./api.js";
import { fillTimings, hideError, showError, showImage } from "./ui.js";
import { guessRgbRange, samplesFromMask, uvToTexel } from "./uv.js";

const $ = (id) => document.getElementById(id);
const DIM = 0.3; // brightness of texels that are not selected

/**
 * Wire up the Complete texture tab.
 * @param {{viewer: import("./viewer.js").MeshViewer}} deps the 3D viewer of the first tab
 * @returns {{setTexture: (url: string) => Promise<void>}}
 */
export function setupComplete({ viewer }) {
  const panel = $("panel-complete");
  const brush = $("brush-canvas");
  const bctx = brush.getContext("2d", { willReadFrequently: true });
  const preview = $("samples-canvas");
  const pctx = preview.getContext("2d");
  const size = brush.width;
  const errorBox = $("complete-error");
  const status = $("complete-status");
  const completeButton = $("complete");
  const useOnMesh = $("use-on-mesh");

  const state = {
    source: null, // ImageData of the texture being brushed
    mask: new Uint8Array(size * size),
    samples: null, // {uv, rgb, rgbRange, origin}
    painting: false,
    completedUrl: null,
    busy: false,
  };
  const setState = (s) => (panel.dataset.state = s); // idle | running | done | error (tests)
  setState("idle");

  function drawBrush() {
    if (!state.source) {
      bctx.fillStyle = "#000";
      bctx.fillRect(0, 0, size, size);
      return;
    }
    const out = new ImageData(size, size);
    const src = state.source.data;
    for (let i = 0; i < size * size; i++) {
      const k = state.mask[i] ? 1 : DIM;
      out.data[4 * i] = src[4 * i] * k;
      out.data[4 * i + 1] = src[4 * i + 1] * k;
      out.data[4 * i + 2] = src[4 * i + 2] * k;
      out.data[4 * i + 3] = 255;
    }
    bctx.putImageData(out, 0, 0);
  }

  function drawSamples() {
    const out = new ImageData(size, size);
    for (let i = 0; i < size * size; i++) out.data[4 * i + 3] = 255;
    const s = state.samples;
    let shown = 0;
    if (s) {
      const scale = s.rgbRange === "0-1" ? 255 : 1;
      s.uv.forEach((p, j) => {
        const c = s.rgb[j];
        if (!Array.isArray(p) || !Array.isArray(c) || p.length < 2 || c.length < 3) return;
        if (![...p, ...c].every((x) => Number.isFinite(x))) return;
        const [row, col] = uvToTexel(p[0], p[1], size, size);
        const i = row * size + col;
        out.data[4 * i] = c[0] * scale;
        out.data[4 * i + 1] = c[1] * scale;
        out.data[4 * i + 2] = c[2] * scale;
        shown++;
      });
    }
    pctx.putImageData(out, 0, 0);
    const n = s ? s.uv.length : 0;
    $("samples-text").textContent = s
      ? `${n} samples from ${s.origin}, rgb_range ${s.rgbRange}` +
        (shown < n ? ` (${n - shown} not drawable here; the service will check them)` : "")
      : "No samples yet.";
    completeButton.disabled = !s || n === 0 || state.busy;
  }

  function samplesFromBrush() {
    const { uv, rgb } = samplesFromMask(state.source, state.mask);
    state.samples = uv.length ? { uv, rgb, rgbRange: "0-255", origin: "the brushed texels" } : null;
    drawSamples();
  }

  async function setTexture(url) {
    const img = new Image();
    img.src = url;
    await img.decode();
    bctx.drawImage(img, 0, 0, size, size);
    state.source = bctx.getImageData(0, 0, size, size);
    state.mask.fill(0);
    drawBrush();
    if (state.samples?.origin === "the brushed texels") {
      state.samples = null;
      drawSamples();
    }
  }

  // Brushing: a disc of `radius` texels around the pointer; erase mode clears instead.
  function paint(e) {
    if (!state.source) return;
    const rect = brush.getBoundingClientRect();
    const cx = ((e.clientX - rect.left) / rect.width) * size;
    const cy = ((e.clientY - rect.top) / rect.height) * size;
    const r = Number($("brush-radius").value);
    const value = $("brush-erase").checked ? 0 : 1;
    for (let row = Math.max(0, Math.floor(cy - r)); row <= Math.min(size - 1, cy + r); row++) {
      for (let col = Math.max(0, Math.floor(cx - r)); col <= Math.min(size - 1, cx + r); col++) {
        if ((col + 0.5 - cx) ** 2 + (row + 0.5 - cy) ** 2 <= r * r) state.mask[row * size + col] = value;
      }
    }
    drawBrush();
  }
  brush.addEventListener("pointerdown", (e) => {
    if (!state.source) return;
    brush.setPointerCapture(e.pointerId);
    state.painting = true;
    paint(e);
  });
  brush.addEventListener("pointermove", (e) => {
    if (state.painting) paint(e);
  });
  const endPaint = () => {
    if (!state.painting) return;
    state.painting = false;
    samplesFromBrush();
  };
  brush.addEventListener("pointerup", endPaint);
  brush.addEventListener("pointercancel", endPaint);

  $("select-all").addEventListener("click", () => {
    if (!state.source) return;
    state.mask.fill(1);
    drawBrush();
    samplesFromBrush();
  });
  $("clear-selection").addEventListener("click", () => {
    state.mask.fill(0);
    drawBrush();
    if (state.samples?.origin === "the brushed texels") state.samples = null;
    drawSamples();
  });
  $("brush-image-input").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (!file) return;
    hideError(errorBox);
    const url = URL.createObjectURL(file);
    try {
      await setTexture(url);
    } catch {
      showError(errorBox, new Error(`The browser cannot decode ${file.name} as an image.`));
    } finally {
      URL.revokeObjectURL(url);
    }
  });

  $("samples-input").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (!file) return;
    hideError(errorBox);
    let data;
    try {
      data = JSON.parse(await file.text());
    } catch (err) {
      showError(errorBox, new Error(`${file.name} is not valid JSON: ${err.message}`));
      return;
    }
    if (!data || typeof data !== "object" || !Array.isArray(data.uv) || !Array.isArray(data.rgb)) {
      showError(
        errorBox,
        new Error(`${file.name} needs two lists, "uv": [[u, v], ...] and "rgb": [[r, g, b], ...].`),
      );
      return;
    }
    const rgbRange = data.rgb_range ?? guessRgbRange(data.rgb);
    state.samples = { uv: data.uv, rgb: data.rgb, rgbRange, origin: file.name };
    drawSamples();
    e.target.value = ""; // choosing the same file again reloads it
  });

  completeButton.addEventListener("click", async () => {
    if (!state.samples || state.busy) return;
    state.busy = true;
    completeButton.disabled = true;
    hideError(errorBox);
    setState("running");
    status.textContent = `Completing from ${state.samples.uv.length} samples…`;
    const t0 = performance.now();
    try {
      const result = await completeTexture(state.samples);
      const roundTrip = performance.now() - t0;
      state.completedUrl = pngDataUrl(result.texture_png);
      await showImage($("completed"), $("completed-placeholder"), state.completedUrl);
      fillTimings($("complete-timings").tBodies[0], result.timings_ms, {
        "round trip (browser)": roundTrip,
      });
      useOnMesh.disabled = !viewer.mesh;
      status.textContent = `Done in ${roundTrip.toFixed(0)} ms.`;
      setState("done");
    } catch (err) {
      showError(errorBox, err);
      status.textContent = "";
      setState("error");
    } finally {
      state.busy = false;
      drawSamples();
    }
  });

  useOnMesh.addEventListener("click", async () => {
    if (!state.completedUrl || !viewer.mesh) return;
    await viewer.setTexture(state.completedUrl);
    status.textContent = "The completed texture is now on the mesh in the Reconstruct tab.";
  });

  drawBrush();
  drawSamples();
  return { setTexture };
}
