// The 3D viewer: the reconstructed hand as a textured three.js mesh with orbit and zoom.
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
    this.mesh = null;
    this.texture = null;
    this.home = null;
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
   * Show a /reconstruct result. Resolves once the mesh (and its texture, when there is one)
   * has been drawn.
   * @param {object} result the API's JSON (vertices, faces, uv, faces_uv)
   * @param {string|null} textureUrl URL of the UV texture image
   */
  async show(result, textureUrl) {
    this._ensureRenderer();
    this.clear();
    const arrays = handGeometryArrays(result.vertices, result.faces, result.uv, result.faces_uv);
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(arrays.position, 3));
    geometry.setAttribute("normal", new THREE.BufferAttribute(arrays.normal, 3));
    if (arrays.uv) geometry.setAttribute("uv", new THREE.BufferAttribute(arrays.uv, 2));
    geometry.computeBoundingSphere();

    const material = new THREE.MeshStandardMaterial({
      color: SKIN,
      roughness: 0.75,
      metalness: 0,
      side: THREE.DoubleSide, // a left hand or a thin finger seen from inside still shows
    });
    this.mesh = new THREE.Mesh(geometry, material);
    this.scene.add(this.mesh);
    this._frame(geometry.boundingSphere);
    if (textureUrl && arrays.uv) await this.setTexture(textureUrl);
    this.render();
  }

  /** Replace the mesh's texture (e.g. with one completed in the second tab). */
  async setTexture(url) {
    if (!this.mesh) return;
    const texture = await new THREE.TextureLoader().loadAsync(url);
    texture.colorSpace = THREE.SRGBColorSpace;
    texture.flipY = true; // PNG row 0 is v = 1 (see uv.js)
    if (this.texture) this.texture.dispose();
    this.texture = texture;
    this.mesh.material.map = texture;
    this.mesh.material.color.set(0xffffff);
    this.mesh.material.needsUpdate = true;
    this.render();
  }

  /**
   * Look at the hand from where the photo was taken (the camera at the origin), close enough
   * that the bounding sphere fills the view.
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
    if (!this.mesh) return;
    this.mesh.material.wireframe = on;
    this.render();
  }

  clear() {
    if (this.mesh) {
      this.scene.remove(this.mesh);
      this.mesh.geometry.dispose();
      this.mesh.material.dispose();
      this.mesh = null;
    }
    if (this.texture) {
      this.texture.dispose();
      this.texture = null;
    }
  }
}
