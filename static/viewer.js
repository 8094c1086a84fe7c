// The 3D viewer: a job's model.glb in three.js with orbit controls. Elements are grouped by the
// prefix of their glTF node name (`boundary:-x`, `point:5`, `sensor:view0`, …) for the toggles;
// a click picks the element under the pointer and reports its node `extras`.
//
// The model is z-up; its root node `avrecon:z_up` turns it into glTF's y-up, so three.js shows
// it upright as loaded. GLTFLoader strips `:` from object names, so the original node names are
// read back through the loader's node associations. The glb is fetched by `api.js` (so the
// bearer token goes with it) and handed to the loader as bytes.

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { fetchBytes } from './api.js';

/** The element types with a toggle, in display order: node-name prefix and label. */
export const ELEMENT_TYPES = [
  ['boundary', 'Boundaries'],
  ['cuboid', 'Cuboids'],
  ['plane', 'Planes'],
  ['reflector', 'Reflectors'],
  ['point', 'Points'],
  ['sensor', 'Sensors'],
];
const OTHER_LABELS = { edges: 'Edges', truth: 'Truth' };
const BACKGROUND = 0x1b2027;
/** What "fit" frames first: surfaces of a room, else measured points (sensor frustums are big). */
const FIT_SURFACES = ['boundary', 'cuboid', 'plane'];
const FIT_POINTS = ['point', 'edges', 'truth', 'reflector'];
const POINT_SIZE_PX = 7;

export class Viewer {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setClearColor(BACKGROUND);
    this.canvas = this.renderer.domElement;
    this.canvas.setAttribute('aria-label', 'The 3D model: drag to orbit, scroll to zoom, click an element for its details');
    this.canvas.setAttribute('role', 'img');
    container.append(this.canvas);

    this.scene = new THREE.Scene();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(2, 5, 3);
    this.scene.add(sun);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.01, 1000);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.addEventListener('change', () => this.render());
    this.controls.listenToKeyEvents(this.canvas);
    this.canvas.tabIndex = 0;

    this.raycaster = new THREE.Raycaster();
    this.elements = new Map(); // prefix -> [Object3D]
    this.names = new Map(); // Object3D -> original node name
    this.highlight = null;
    this.onPick = () => {};

    let down = null;
    this.canvas.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
    this.canvas.addEventListener('pointerup', (e) => {
      if (down && Math.hypot(e.clientX - down[0], e.clientY - down[1]) < 5) this.pick(e);
      down = null;
    });
    this.canvas.addEventListener('keydown', (e) => {
      if (e.key === 'Escape') this.select(null);
      else if (e.key === '+' || e.key === '=') this.zoom(0.8);
      else if (e.key === '-' || e.key === '_') this.zoom(1.25);
    });
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
    this.resize();
  }

  resize() {
    const width = Math.max(1, this.container.clientWidth);
    const height = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() { this.renderer.render(this.scene, this.camera); }

  /** Move the camera toward (factor < 1) or away from the orbit target. */
  zoom(factor) {
    const target = this.controls.target;
    this.camera.position.sub(target).multiplyScalar(factor).add(target);
    this.controls.update();
  }

  /** Load the model at `url`: fetched by the page (with the token, when one is set), then parsed. */
  async load(url) {
    const bytes = await fetchBytes(url);
    const gltf = await new GLTFLoader().parseAsync(bytes, '');
    const root = gltf.scene;
    const nodes = gltf.parser.json.nodes ?? [];
    for (const [object, assoc] of gltf.parser.associations) {
      if (object.isObject3D && assoc?.nodes !== undefined && nodes[assoc.nodes]?.name) {
        this.names.set(object, nodes[assoc.nodes].name);
      }
    }
    root.traverse((object) => {
      const name = this.names.get(object);
      if (!name || !name.includes(':') || name.startsWith('avrecon:')) return;
      const prefix = name.slice(0, name.indexOf(':'));
      if (!this.elements.has(prefix)) this.elements.set(prefix, []);
      this.elements.get(prefix).push(object);
      object.traverse((o) => {
        if (o.isPoints) { o.material.size = POINT_SIZE_PX; o.material.sizeAttenuation = false; }
      });
    });
    this.model = root;
    this.scene.add(root);
    this.fit();
  }

  /** The toggles to offer: `[prefix, label, count]`, the six element types first. */
  types() {
    const known = ELEMENT_TYPES.map(([p, label]) => [p, label, this.elements.get(p)?.length ?? 0]);
    const others = [...this.elements.keys()]
      .filter((p) => !ELEMENT_TYPES.some(([k]) => k === p))
      .map((p) => [p, OTHER_LABELS[p] ?? p, this.elements.get(p).length]);
    return [...known, ...others];
  }

  setVisible(prefix, visible) {
    for (const object of this.elements.get(prefix) ?? []) object.visible = visible;
    if (!visible && this.highlight && this.prefixOf(this.highlight.object) === prefix) this.select(null);
    this.render();
  }

  prefixOf(object) {
    const name = this.names.get(object) ?? '';
    return name.slice(0, name.indexOf(':'));
  }

  /** Frame the model: the room's surfaces, else the measured points, else everything. */
  fit() {
    if (!this.model) return;
    this.model.updateMatrixWorld(true);
    const box = new THREE.Box3();
    const pick = (prefixes) => prefixes.flatMap((p) => (this.elements.get(p) ?? []).filter(isShown));
    const focus = [FIT_SURFACES, FIT_POINTS].map(pick).find((objects) => objects.length) ?? [];
    for (const object of (focus.length ? focus : [this.model])) box.expandByObject(object);
    if (box.isEmpty()) box.setFromObject(this.model);
    const centre = box.getCenter(new THREE.Vector3());
    const radius = Math.max(box.getSize(new THREE.Vector3()).length() / 2, 0.05);
    const distance = radius / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2));
    // From the front-left, above (three's +y is the model's +z; -z is the model's +y).
    const direction = new THREE.Vector3(-0.55, 0.6, 1).normalize();
    this.camera.position.copy(centre).addScaledVector(direction, distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.update();
    this.raycaster.params.Points.threshold = radius / 40;
    this.raycaster.params.Line.threshold = radius / 60;
    this.render();
  }

  pick(event) {
    const rect = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(
      ((event.clientX - rect.left) / rect.width) * 2 - 1,
      -((event.clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    const hits = this.raycaster.intersectObject(this.scene, true).filter((h) => isShown(h.object));
    for (const hit of hits) {
      const element = this.elementOf(hit.object);
      if (element) { this.select(element); return; }
    }
    this.select(null);
  }

  elementOf(object) {
    for (let o = object; o; o = o.parent) {
      const name = this.names.get(o);
      if (name && name.includes(':') && !name.startsWith('avrecon:')) return o;
    }
    return null;
  }

  select(object) {
    if (this.highlight) { this.scene.remove(this.highlight.box); this.highlight.box.dispose(); this.highlight = null; }
    if (object) {
      const box = new THREE.BoxHelper(object, 0xffd33d);
      this.scene.add(box);
      this.highlight = { object, box };
    }
    this.render();
    this.onPick(object ? { name: this.names.get(object), extras: object.userData ?? {} } : null);
  }

  dispose() {
    this.resizeObserver.disconnect();
    this.controls.dispose();
    this.renderer.dispose();
    this.canvas.remove();
  }
}

function isShown(object) {
  for (let o = object; o; o = o.parent) if (!o.visible) return false;
  return true;
}
