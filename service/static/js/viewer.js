// The 3D viewer: the reconstructed hands as textured three.js meshes with orbit and zoom.
// One photo may give several hands; the viewer holds a mesh per hand and shows either the
// selected one or all of them, framed from where the photo was taken.
//
// The API's mesh is in the OpenCV camera frame (x right, y down, z forward, metres);
// three.js looks down -z with y up, so every point becomes (x, -y, -z). Negating two axes is a
// rotation (180 degrees about x), so handedness and face winding are kept. The API indexes
// positions (`faces` into `vertices`) and UVs (`faces_uv` into `uv`) separately, because a
// vertex on a UV seam has several UVs: the geometry is therefore de-indexed, one entry per
// face corner. Normals are averaged per mesh vertex before de-indexing, so seams stay smooth.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const SKIN = 0xd9a38a;
const BACKGROUND = 0x23272e;
const FOV_DEG = 35;

/**
 * Per-corner attributes for a mesh with separate position and UV indices.
 * @param {number[][]} vertices (V, 3) OpenCV camera frame
 * @param {number[][]} faces (F, 3) into vertices
 * @param {number[][]|null} uv (Vt, 2)
 * @param {number[][]|null} facesUv (F, 3) into uv
 * @returns {{position: Float32Array, normal: Float32Array, uv: Float32Array|null}} 3F corners
 */
export function handGeometryArrays(vertices, faces, uv, facesUv) {
  const nv = vertices.length;
  const p = new Float32Array(nv * 3);
  vertices.forEach(([x, y, z], i) => {
    p[3 * i] = x;
    p[3 * i + 1] = -y;
    p[3 * i + 2] = -z;
  });

  // Area-weighted vertex normals (the cross product's length is twice the face area).
  const vn = new Float32Array(nv * 3);
  for (const [a, b, c] of faces) {
    const e1 = [p[3 * b] - p[3 * a], p[3 * b + 1] - p[3 * a + 1], p[3 * b + 2] - p[3 * a + 2]];
    const e2 = [p[3 * c] - p[3 * a], p[3 * c + 1] - p[3 * a + 1], p[3 * c + 2] - p[3 * a + 2]];
    const n = [
      e1[1] * e2[2] - e1[2] * e2[1],
      e1[2] * e2[0] - e1[0] * e2[2],
      e1[0] * e2[1] - e1[1] * e2[0],
    ];
    for (const v of [a, b, c]) {
      vn[3 * v] += n[0];
      vn[3 * v + 1] += n[1];
      vn[3 * v + 2] += n[2];
    }
  }
  for (let v = 0; v < nv; v++) {
    const len = Math.hypot(vn[3 * v], vn[3 * v + 1], vn[3 * v + 2]) || 1;
    vn[3 * v] /= len;
    vn[3 * v + 1] /= len;
    vn[3 * v + 2] /= len;
  }

  const nf = faces.length;
  const position = new Float32Array(nf * 9);
  const normal = new Float32Array(nf * 9);
  const hasUv = Array.isArray(uv) && Array.isArray(facesUv) && facesUv.length === nf;
  const corners = hasUv ? new Float32Array(nf * 6) : null;
  for (let f = 0; f < nf; f++) {
    for (let k = 0; k < 3; k++) {
      const v = faces[f][k];
      const o = 9 * f + 3 * k;
      position.set([p[3 * v], p[3 * v + 1], p[3 * v + 2]], o);
      normal.set([vn[3 * v], vn[3 * v + 1], vn[3 * v + 2]], o);
      if (hasUv) corners.set(uv[facesUv[f][k]], 6 * f + 2 * k);
    }
  }
  return { position, normal, uv: corners };
}

export class MeshViewer {
  /** @param {HTMLElement} container the element the canvas fills */
  constructor(container) {
    this.container = container;
    this.renderer = null;
    this.meshes = []; // one THREE.Mesh per hand, in the API's order
    this.selected = 0; // the hand shown alone, and the one setTexture changes
    this.showAll = false;
    this.wireframe = false;
    this.home = null;
  }

  /** The selected hand's mesh, or null before the first result. */
  get mesh() {
    return this.meshes[this.selected] || null;
  }

  /** Create the WebGL context on first use; throws with a readable message without WebGL. */
  _ensureRenderer() {
    if (this.renderer) return;
    let renderer;
    try {
      // preserveDrawingBuffer: the canvas can be read back (screenshots, the e2e test).
      renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    } catch (err) {
      throw new Error(`This browser cannot show the 3D viewer (WebGL unavailable: ${err.message}).`);
    }
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setClearColor(BACKGROUND, 1);
    renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.container.replaceChildren(renderer.domElement);
    renderer.domElement.id = "mesh-canvas";
    this.renderer = renderer;

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(FOV_DEG, 1, 0.001, 100);
    this.scene.add(this.camera);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x55504a, 2.0));
    const headlight = new THREE.DirectionalLight(0xffffff, 1.6);
    headlight.position.set(0.3, 0.5, 1);
    this.camera.add(headlight); // follows the view, so the visible side is always lit

    this.controls = new OrbitControls(this.camera, renderer.domElement);
    this.controls.addEventListener("change", () => this.render());

    new ResizeObserver(() => this._resize()).observe(this.container);
    this._resize();
  }

  _resize() {
    const { clientWidth: w, clientHeight: h } = this.container;
    if (!this.renderer || w === 0 || h === 0) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    if (this.renderer) this.renderer.render(this.scene, this.camera);
  }

  /**
   * Show the hands of one /reconstruct result (the first selected, alone). Resolves once the
   * meshes (and their textures, where there are any) have been drawn.
   * @param {{mesh: object, textureUrl: string|null}[]} hands per hand the API's object
   *   (vertices, faces, uv, faces_uv) and the URL of its UV texture image
   */
  async show(hands) {
    this._ensureRenderer();
    this.clear();
    for (const { mesh } of hands) {
      const arrays = handGeometryArrays(mesh.vertices, mesh.faces, mesh.uv, mesh.faces_uv);
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute("position", new THREE.BufferAttribute(arrays.position, 3));
      geometry.setAttribute("normal", new THREE.BufferAttribute(arrays.normal, 3));
      if (arrays.uv) geometry.setAttribute("uv", new THREE.BufferAttribute(arrays.uv, 2));
      geometry.computeBoundingSphere();
      const material = new THREE.MeshStandardMaterial({
        color: SKIN,
        roughness: 0.75,
        metalness: 0,
        wireframe: this.wireframe,
        side: THREE.DoubleSide, // a left hand or a thin finger seen from inside still shows
      });
      const m = new THREE.Mesh(geometry, material);
      this.meshes.push(m);
      this.scene.add(m);
    }
    await Promise.all(
      hands.map(({ textureUrl }, i) =>
        textureUrl && this.meshes[i].geometry.getAttribute("uv")
          ? this._applyTexture(this.meshes[i], textureUrl)
          : null,
      ),
    );
    this.selected = 0;
    this._showSelection();
  }

  /**
   * Which hands are drawn: the hand at `index` alone, or (`all`) every hand; the view is
   * framed on what is drawn.
   */
  select(index, all = this.showAll) {
    if (index >= 0 && index < this.meshes.length) this.selected = index;
    this.showAll = all;
    this._showSelection();
  }

  _showSelection() {
    if (!this.meshes.length) {
      this.render();
      return;
    }
    const shown = this.meshes.filter((m, i) => {
      m.visible = this.showAll || i === this.selected;
      return m.visible;
    });
    const box = new THREE.Box3();
    for (const m of shown) box.expandByObject(m);
    this._frame(box.getBoundingSphere(new THREE.Sphere()));
    this.render();
  }

  async _applyTexture(mesh, url) {
    const texture = await new THREE.TextureLoader().loadAsync(url);
    texture.colorSpace = THREE.SRGBColorSpace;
    texture.flipY = true; // PNG row 0 is v = 1 (see uv.js)
    if (mesh.material.map) mesh.material.map.dispose();
    mesh.material.map = texture;
    mesh.material.color.set(0xffffff);
    mesh.material.needsUpdate = true;
  }

  /** Replace the selected hand's texture (e.g. with one completed in the second tab). */
  async setTexture(url) {
    if (!this.mesh) return;
    await this._applyTexture(this.mesh, url);
    this.render();
  }

  /**
   * Look at the hands from where the photo was taken (the camera at the origin), close
   * enough that the bounding sphere fills the view.
   */
  _frame(sphere) {
    const centre = sphere.center.clone();
    const towardPhotoCamera = centre.clone().negate();
    if (towardPhotoCamera.lengthSq() < 1e-12) towardPhotoCamera.set(0, 0, 1);
    towardPhotoCamera.normalize();
    const radius = Math.max(sphere.radius, 1e-3);
    const distance = (radius / Math.sin(THREE.MathUtils.degToRad(FOV_DEG) / 2)) * 1.1;
    this.camera.position.copy(centre).addScaledVector(towardPhotoCamera, distance);
    this.camera.up.set(0, 1, 0);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.minDistance = radius * 0.5;
    this.controls.maxDistance = distance * 20;
    this.controls.update();
    this.home = { position: this.camera.position.clone(), target: centre };
  }

  resetView() {
    if (!this.home) return;
    this.camera.position.copy(this.home.position);
    this.controls.target.copy(this.home.target);
    this.controls.update();
    this.render();
  }

  setWireframe(on) {
    this.wireframe = on;
    for (const m of this.meshes) m.material.wireframe = on;
    this.render();
  }

  /** Remove every mesh (the canvas then shows the background only). */
  clear() {
    for (const m of this.meshes) {
      this.scene.remove(m);
      m.geometry.dispose();
      if (m.material.map) m.material.map.dispose();
      m.material.dispose();
    }
    this.meshes = [];
    this.selected = 0;
    this.home = null;
    this.render();
  }
}
