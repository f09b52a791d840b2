// UV convention of the whole project (handtex/uv.py): u right, v up, texture row = (1 - v) * H.
// Texel (row r, col c) of an H x W texture has its centre at u = (c + 0.5) / W,
// v = 1 - (r + 0.5) / H. A PNG's first row is the top of the texture (v near 1), which is
// also what three.js expects with its default `texture.flipY = true`.

/** UV of the centre of texel (row, col). */
export function texelCentreUv(row, col, height, width) {
  return [(col + 0.5) / width, 1 - (row + 0.5) / height];
}

/** Texel (row, col) that contains a UV point, clamped to the texture. */
export function uvToTexel(u, v, height, width) {
  const col = Math.min(width - 1, Math.max(0, Math.floor(u * width)));
  const row = Math.min(height - 1, Math.max(0, Math.floor((1 - v) * height)));
  return [row, col];
}

/**
 * (uv, rgb) samples, rgb in 0-255, from the texels of `imageData` selected in `mask`
 * (a Uint8Array of H * W, row-major from the top row).
 */
export function samplesFromMask(imageData, mask) {
  const { width, height, data } = imageData;
  const uv = [];
  const rgb = [];
  for (let row = 0; row < height; row++) {
    for (let col = 0; col < width; col++) {
      const i = row * width + col;
      if (!mask[i]) continue;
      uv.push(texelCentreUv(row, col, height, width));
      rgb.push([data[4 * i], data[4 * i + 1], data[4 * i + 2]]);
    }
  }
  return { uv, rgb };
}

/**
 * rgb_range for samples read from a file when it does not say: "0-255" as soon as one
 * channel is above 1, "0-1" otherwise.
 */
export function guessRgbRange(rgb) {
  for (const c of rgb) {
    if (Array.isArray(c) && c.some((x) => typeof x === "number" && x > 1)) return "0-255";
  }
  return "0-1";
}
