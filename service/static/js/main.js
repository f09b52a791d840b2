// Entry point of the demo page: tabs, the API key setting, and the two tabs wired together
// (each new reconstruction's texture becomes the brushable texture of the second tab).

import { apiKey, setApiKey } from "./api.js";
import { setupComplete } from "./complete.js";
import { setupReconstruct } from "./reconstruct.js";

function setupTabs() {
  const tabs = [...document.querySelectorAll('[role="tab"]')];
  for (const tab of tabs) {
    tab.addEventListener("click", () => {
      for (const other of tabs) {
        const selected = other === tab;
        other.classList.toggle("active", selected);
        other.setAttribute("aria-selected", String(selected));
        document.getElementById(other.getAttribute("aria-controls")).hidden = !selected;
      }
    });
  }
}

function setupApiKey() {
  const input = document.getElementById("api-key");
  input.value = apiKey();
  input.addEventListener("change", () => setApiKey(input.value.trim()));
}

setupTabs();
setupApiKey();
let complete = null;
const { viewer } = setupReconstruct({
  onTexture: (url) => complete?.setTexture(url),
});
complete = setupComplete({ viewer });
document.body.dataset.ready = "true"; // the modules loaded (the e2e test waits for this)
