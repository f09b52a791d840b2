// Calls to the HandTex HTTP API. Every failure becomes an ApiError whose message is what the
// API said (its JSON `detail`), or what went wrong on the way (network, non-JSON reply), so
// the page can always show a sentence instead of going blank.
//
// URLs are relative ("reconstruct", not "/reconstruct") so the page also works when the
// service is mounted under a path prefix.

const API_KEY_STORAGE = "handtex.apiKey";

export class ApiError extends Error {
  /** @param {string} message what to show, verbatim  @param {number|null} status HTTP status */
  constructor(message, status = null) {
    super(message);
    this.name = "ApiError";
    this.status = status;
  }
}

export function apiKey() {
  return window.localStorage.getItem(API_KEY_STORAGE) || "";
}

export function setApiKey(key) {
  if (key) window.localStorage.setItem(API_KEY_STORAGE, key);
  else window.localStorage.removeItem(API_KEY_STORAGE);
}

function authHeaders() {
  const key = apiKey();
  return key ? { "X-API-Key": key } : {};
}

/**
 * The message an error body carries. FastAPI sends {"detail": "..."} for HTTPException and
 * {"detail": [{loc, msg, ...}, ...]} for request validation; anything else is shown as text.
 */
export function errorMessage(status, statusText, bodyText) {
  let body = null;
  try {
    body = JSON.parse(bodyText);
  } catch {
    // not JSON: fall through to the raw text
  }
  if (body && typeof body === "object" && "detail" in body) {
    const detail = body.detail;
    if (typeof detail === "string") return detail;
    if (Array.isArray(detail)) {
      return detail
        .map((d) => {
          if (d && typeof d === "object" && "msg" in d) {
            const loc = Array.isArray(d.loc) ? d.loc.filter((p) => p !== "body").join(".") : "";
            return loc ? `${loc}: ${d.msg}` : String(d.msg);
          }
          return typeof d === "string" ? d : JSON.stringify(d);
        })
        .join("\n");
    }
    return JSON.stringify(detail);
  }
  const text = (bodyText || "").trim();
  if (text) return text.length > 500 ? `${text.slice(0, 500)}…` : text;
  return `HTTP ${status} ${statusText || ""}`.trim();
}

async function request(url, init) {
  let response;
  try {
    response = await fetch(url, { ...init, headers: { ...authHeaders(), ...(init.headers || {}) } });
  } catch (err) {
    throw new ApiError(
      `Network error: could not reach the service at ${new URL(url, document.baseURI)} (${err.message}).`,
    );
  }
  if (!response.ok) {
    const text = await response.text().catch(() => "");
    throw new ApiError(errorMessage(response.status, response.statusText, text), response.status);
  }
  return response;
}

async function json(response) {
  const text = await response.text();
  try {
    return JSON.parse(text);
  } catch {
    throw new ApiError(`The service answered ${response.status} but not with JSON: ${text.slice(0, 200)}`);
  }
}

/**
 * POST /reconstruct. Without a box the service's hand detector finds the hands (`hands`
 * "all": every one); with a box it reconstructs the hand inside it (`hands` "one").
 * @param {{image: File|Blob, bbox: number[]|null, side: "auto"|"right"|"left",
 *          hands?: "one"|"all", format?: "json"|"glb"}} input
 * @returns {Promise<object|Blob>} the JSON result (one hand's object for hands=one,
 *   {image_size, hands, overlay_png, timings_ms} for hands=all), or the GLB as a Blob
 */
export async function reconstruct({ image, bbox, side, hands = "one", format = "json" }) {
  const form = new FormData();
  form.append("image", image, image.name || "image");
  if (bbox) form.append("bbox", bbox.map((x) => Math.round(x)).join(","));
  form.append("side", side);
  form.append("hands", hands);
  form.append("format", format);
  if (format === "json") form.append("include", "texture,overlay");
  const response = await request("reconstruct", { method: "POST", body: form });
  return format === "glb" ? response.blob() : json(response);
}

/**
 * A /reconstruct JSON answer as a list of hands, whichever `hands` mode produced it: a
 * hands=one object becomes a one-hand list, so one code path renders both.
 * @returns {{image_size: number[], hands: object[], overlay_png: string|null, timings_ms: object}}
 */
export function asHandList(result) {
  if (Array.isArray(result.hands)) return result;
  return {
    image_size: result.image_size,
    hands: [result],
    overlay_png: result.overlay_png ?? null,
    timings_ms: result.timings_ms || {},
  };
}

/**
 * POST /complete-texture with format=json.
 * @param {{uv: number[][], rgb: number[][], rgbRange: "0-1"|"0-255"}} samples
 * @returns {Promise<{texture_png: string, size: number, timings_ms: object}>}
 */
export async function completeTexture({ uv, rgb, rgbRange }) {
  const response = await request("complete-texture", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ uv, rgb, rgb_range: rgbRange, format: "json" }),
  });
  return json(response);
}

/** A data: URL for a base64 PNG from the API. */
export function pngDataUrl(base64) {
  return `data:image/png;base64,${base64}`;
}
