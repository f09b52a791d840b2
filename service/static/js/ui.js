// Small DOM helpers shared by both tabs: error boxes, timing tables, images from data URLs.

import { ApiError } from "./api.js";

/** Show `err` in `box` as the API's message, verbatim; the HTTP status goes in a tag. */
export function showError(box, err) {
  const message = err instanceof Error ? err.message : String(err);
  const code = document.createElement("span");
  code.className = "code";
  code.textContent = err instanceof ApiError && err.status ? String(err.status) : "Error";
  const text = document.createElement("span");
  text.className = "message";
  text.textContent = message;
  box.replaceChildren(code, text);
  box.hidden = false;
}

export function hideError(box) {
  box.replaceChildren();
  box.hidden = true;
}

/** Fill a two-column table body with the stages in `timings` (total last), in ms. */
export function fillTimings(tbody, timings, extra = {}) {
  const rows = Object.entries(timings || {}).filter(([k]) => k !== "total");
  if (timings && "total" in timings) rows.push(["total", timings.total]);
  for (const [k, v] of Object.entries(extra)) rows.push([k, v]);
  tbody.replaceChildren(
    ...rows.map(([stage, ms]) => {
      const tr = document.createElement("tr");
      if (stage === "total") tr.className = "total";
      const name = document.createElement("td");
      name.textContent = stage;
      const value = document.createElement("td");
      value.className = "num";
      value.textContent = typeof ms === "number" ? ms.toFixed(1) : String(ms);
      tr.append(name, value);
      return tr;
    }),
  );
}

/** Decode `url` into `img`, then show it in place of its placeholder. */
export async function showImage(img, placeholder, url) {
  img.src = url;
  await img.decode();
  img.hidden = false;
  placeholder.hidden = true;
}


/** Hide `img` and show its placeholder again (a result without that image). */
export function hideImage(img, placeholder) {
  img.hidden = true;
  img.removeAttribute("src");
  placeholder.hidden = false;
}
