// The 3D view: renderer, camera and orbit navigation (move, pan, tilt, zoom), lights, the table
// as a thin dark grey surface, landmarks as semi-transparent green labelled boxes, and the robot
// from its URDF (urdf-loader, meshes served by the app under /robot/<name>/meshes/...) with the
// joints of SCENE.joints. World coordinates are the robot's base_link: metres, z up.

import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import URDFLoader from 'urdf-loader';
import {
  BACKGROUND,
  LANDMARK_LABEL_SCREEN,
  LANDMARK_GREEN,
  LANDMARK_OPACITY,
  TABLE_DARK_GREY,
  TABLE_THICKNESS_M,
} from './style.js';

THREE.Object3D.DEFAULT_UP.set(0, 0, 1);

const CAMERA_POSITION = [0.05, -1.55, 1.85]; // [m] right of the robot, above: the table and both arms in view
const CAMERA_TARGET = [0.72, 0.05, 0.62]; // [m] over the table
const ROBOT_OPACITY = 0.55; // the robot is drawn see-through so markers behind an arm stay visible
const FOCUS_DISTANCE_M = 0.8; // camera distance after focusing on a step
const FOV_DEG = 45;
// A sprite without size attenuation of scale s spans s / (2 tan(fov / 2)) of the view's height.
const SPRITE_SCALE_PER_SCREEN = 2 * Math.tan((FOV_DEG * Math.PI) / 360);

/** [x, y, z, qx, qy, qz, qw] -> (Vector3, Quaternion). */
export function poseParts(pose) {
  return [new THREE.Vector3(pose[0], pose[1], pose[2]), new THREE.Quaternion(pose[3], pose[4], pose[5], pose[6])];
}

export function objectPose(obj) {
  const p = obj.position;
  const q = obj.quaternion;
  return [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
}

/**
 * A camera-facing text label of constant size on screen (`height`: a fraction of the view's
 * height), a sprite with a canvas texture: no image is fetched.
 */
export function textSprite(text, { height, color = '#111', background = 'rgba(255,255,255,0.85)', border = null } = {}) {
  const px = 48;
  const pad = 10;
  const canvas = document.createElement('canvas');
  const ctx = canvas.getContext('2d');
  ctx.font = `bold ${px}px sans-serif`;
  const w = Math.ceil(ctx.measureText(text).width) + 2 * pad;
  canvas.width = w;
  canvas.height = px + 2 * pad;
  ctx.font = `bold ${px}px sans-serif`;
  ctx.fillStyle = background;
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (border) {
    ctx.strokeStyle = border;
    ctx.lineWidth = 8;
    ctx.strokeRect(0, 0, canvas.width, canvas.height);
  }
  ctx.fillStyle = color;
  ctx.textBaseline = 'middle';
  ctx.fillText(text, pad, canvas.height / 2 + 2);
  const texture = new THREE.CanvasTexture(canvas);
  texture.colorSpace = THREE.SRGBColorSpace;
  const material = new THREE.SpriteMaterial({ map: texture, depthTest: false, transparent: true, sizeAttenuation: false });
  const sprite = new THREE.Sprite(material);
  const s = height * SPRITE_SCALE_PER_SCREEN;
  sprite.scale.set((s * canvas.width) / canvas.height, s, 1);
  sprite.renderOrder = 10;
  return sprite;
}

const SKELETON_GREY = 0x8a8f98;
// A robot whose URDF has no visual geometry (robots/models/fetch.urdf is kinematic only: no
// meshes, no collision shapes) is drawn with primitive shapes: the LENGTHS come from the URDF's
// joint offsets; the THICKNESSES are assumed (not in the model): Fetch's arm about 11 cm thick,
// its round mobile base 56 cm across (the datasheet's footprint) and as tall as the torso joint
// stands above base_link, its torso column 20 cm square.
const LINK_RADIUS_M = 0.055; // [m] assumed: an arm link
const JOINT_RADIUS_M = 0.06; // [m] assumed: the ball at a joint
const BASE_RADIUS_M = 0.28; // [m] assumed: the round base under the first joint above base_link
const COLUMN_SIDE_M = 0.2; // [m] assumed: the column from the torso joint to the next joint

/**
 * The body of a robot whose URDF has no visual geometry: a round base from base_link up to the
 * first joint above it, a square column for the link that joint lifts (up to its child joint),
 * and a cylinder along each other joint offset with a ball at each joint, each in its link's
 * own frame so they follow the joints (named `body:<link>` for the tests).
 */
function addBody(robot) {
  let meshes = 0;
  robot.traverse((o) => {
    if (o.isMesh) meshes += 1;
  });
  if (meshes) return;
  const material = new THREE.MeshStandardMaterial({ color: SKELETON_GREY, roughness: 0.7 });
  const joints = [];
  robot.traverse((o) => {
    if (o.isURDFJoint && o.parent) joints.push(o);
  });
  const up = new THREE.Vector3(0, 1, 0); // three's cylinders and boxes stand along y
  const first = joints.find((j) => j.parent === robot && j.position.z > 0.1);
  const column = first?.children.find((c) => c.isURDFLink);
  for (const j of joints) {
    const d = j.position.clone();
    const len = d.length();
    let shape = null;
    if (j === first) {
      shape = new THREE.Mesh(new THREE.CylinderGeometry(BASE_RADIUS_M, BASE_RADIUS_M, d.z, 32), material);
      shape.position.set(d.x, d.y, d.z / 2);
      shape.quaternion.setFromUnitVectors(up, new THREE.Vector3(0, 0, 1));
    } else if (len > 1e-4 && column && j.parent === column) {
      shape = new THREE.Mesh(new THREE.BoxGeometry(COLUMN_SIDE_M, len, COLUMN_SIDE_M), material);
      shape.position.copy(d).multiplyScalar(0.5);
      shape.quaternion.setFromUnitVectors(up, d.normalize());
    } else if (len > 1e-4) {
      shape = new THREE.Mesh(new THREE.CylinderGeometry(LINK_RADIUS_M, LINK_RADIUS_M, len, 16), material);
      shape.position.copy(d).multiplyScalar(0.5);
      shape.quaternion.setFromUnitVectors(up, d.normalize());
    }
    if (shape) {
      shape.name = `body:${j.parent.urdfName || j.parent.name}`;
      j.parent.add(shape);
    }
    if (j !== first) j.add(new THREE.Mesh(new THREE.SphereGeometry(JOINT_RADIUS_M, 16, 12), material));
  }
}

/** The robot is scenery: see-through, and clicks pass to the markers. */
function seeThrough(robot) {
  robot.traverse((o) => {
    if (!o.isMesh) return;
    o.raycast = () => {};
    for (const m of Array.isArray(o.material) ? o.material : [o.material]) {
      m.transparent = true;
      m.opacity = ROBOT_OPACITY;
      m.depthWrite = false;
    }
  });
}

export class View {
  /** @param {HTMLElement} container the element the canvas fills */
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(BACKGROUND);
    this.camera = new THREE.PerspectiveCamera(FOV_DEG, 1, 0.02, 30);
    this.camera.position.set(...CAMERA_POSITION);
    this.orbit = new OrbitControls(this.camera, this.renderer.domElement);
    this.orbit.target.set(...CAMERA_TARGET);
    this.orbit.enableDamping = false;
    this.orbit.addEventListener('change', () => this.requestRender());
    this.orbit.update();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x707070, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(1.5, -1.0, 3.0);
    this.scene.add(sun);
    this.world = new THREE.Group(); // table, landmarks, robot: replaced with each scene
    this.scene.add(this.world);
    this.landmarks = new Map(); // landmark_id -> box mesh
    this.robot = null;
    this.onFrame = []; // callbacks (dt seconds) run before each render
    // Frames are drawn on demand (requestRender), or every frame while `animating` (the
    // instructions' animation): a still view schedules nothing and costs no CPU or GPU.
    this._animating = false;
    this._resize = () => this.resize();
    new ResizeObserver(this._resize).observe(container);
    this.resize();
    this._last = performance.now();
    this._scheduled = false;
    this.requestRender();
  }

  resize() {
    const w = Math.max(this.container.clientWidth, 1);
    const h = Math.max(this.container.clientHeight, 1);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.classList.add('view-canvas');
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  get animating() {
    return this._animating;
  }

  set animating(on) {
    this._animating = on;
    if (on) this.requestRender();
  }

  requestRender() {
    if (this._scheduled || this._disposed) return;
    this._scheduled = true;
    requestAnimationFrame(() => this.frame());
  }

  frame() {
    this._scheduled = false;
    if (this._disposed) return;
    const now = performance.now();
    const dt = Math.min((now - this._last) / 1000, 0.1);
    this._last = now;
    for (const f of this.onFrame) f(dt);
    this.renderer.render(this.scene, this.camera);
    this.frames = (this.frames ?? 0) + 1;
    if (this._animating) this.requestRender();
  }

  /** Table, landmarks and robot of SCENE (pbd/web/API.md); resolves once the robot is loaded. */
  async setScene(scene) {
    this.ready = false;
    this.world.clear();
    this.landmarks.clear();
    const t = scene.table;
    if (t) {
      const [x0, x1] = t.x;
      const [y0, y1] = t.y;
      const table = new THREE.Mesh(
        new THREE.BoxGeometry(x1 - x0, y1 - y0, TABLE_THICKNESS_M),
        new THREE.MeshStandardMaterial({ color: TABLE_DARK_GREY, roughness: 0.9 }),
      );
      table.position.set((x0 + x1) / 2, (y0 + y1) / 2, t.height - TABLE_THICKNESS_M / 2);
      table.name = 'table';
      this.world.add(table);
    }
    for (const lm of scene.landmarks ?? []) {
      const [l, w, h] = lm.dims;
      const box = new THREE.Mesh(
        new THREE.BoxGeometry(l, w, h),
        new THREE.MeshStandardMaterial({ color: LANDMARK_GREEN, transparent: true, opacity: LANDMARK_OPACITY, depthWrite: false }),
      );
      const edges = new THREE.LineSegments(new THREE.EdgesGeometry(box.geometry), new THREE.LineBasicMaterial({ color: 0x1a7a28 }));
      box.add(edges);
      const [p, q] = poseParts(lm.pose_base);
      box.position.copy(p);
      box.quaternion.copy(q);
      box.name = `landmark:${lm.landmark_id}`;
      const label = textSprite(lm.label ?? lm.landmark_id, { color: '#0b4d16', height: LANDMARK_LABEL_SCREEN });
      label.position.set(0, 0, h / 2 + 0.02);
      box.add(label);
      this.world.add(box);
      this.landmarks.set(lm.landmark_id, box);
    }
    await this.loadRobot(scene);
    this.ready = true;
    this.requestRender();
  }

  /** The robot of SCENE with its joints; loaded once per URDF and kept across scenes. */
  async loadRobot(scene) {
    if (!scene.urdf) {
      this.robot?.removeFromParent();
      return null;
    }
    if (this.robotUrl !== scene.urdf) {
      this.robot?.removeFromParent();
      this.robot = await this._fetchRobot(scene.urdf);
      this.robotUrl = scene.urdf;
    }
    if (this.robot) {
      for (const [name, value] of Object.entries(scene.joints ?? {})) {
        if (this.robot.joints[name]) this.robot.joints[name].setJointValue(value);
      }
      this.scene.add(this.robot);
    }
    return this.robot;
  }

  _fetchRobot(url) {
    return new Promise((resolve) => {
      const manager = new THREE.LoadingManager();
      const loader = new URDFLoader(manager);
      loader.parseCollision = false;
      let robot = null;
      manager.onLoad = () => {
        if (robot) addBody(robot);
        if (robot) seeThrough(robot); // the meshes arrive after the URDF
        resolve(robot);
      };
      manager.onError = (url) => console.warn(`robot mesh not loaded: ${url}`);
      loader.load(
        url,
        (r) => {
          robot = r;
          robot.name = 'robot';
          seeThrough(robot);
        },
        undefined,
        (err) => {
          console.warn(`robot not loaded: ${err}`);
          resolve(null);
        },
      );
    });
  }

  /** Moves the orbit target onto `point` (Vector3) and the camera to FOCUS_DISTANCE_M from it. */
  focusOn(point) {
    const dir = this.camera.position.clone().sub(this.orbit.target).normalize();
    this.orbit.target.copy(point);
    this.camera.position.copy(point).addScaledVector(dir, FOCUS_DISTANCE_M);
    this.orbit.update();
  }

  /** The first view resetCamera() goes back to: camera and orbit target [m]; null: the 2014 table's. */
  setHome(position, target) {
    this.home = position && target ? { position, target } : null;
  }

  resetCamera() {
    this.camera.position.set(...(this.home?.position ?? CAMERA_POSITION));
    this.orbit.target.set(...(this.home?.target ?? CAMERA_TARGET));
    this.orbit.update();
  }

  /** Page (client) coordinates [x, y] in CSS pixels of a world point (Vector3). */
  toClient(point) {
    const v = point.clone().project(this.camera);
    const rect = this.renderer.domElement.getBoundingClientRect();
    return [rect.left + ((v.x + 1) / 2) * rect.width, rect.top + ((1 - v.y) / 2) * rect.height];
  }

  /** Normalised device coordinates of a pointer event. */
  ndc(event) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    return new THREE.Vector2(((event.clientX - rect.left) / rect.width) * 2 - 1, -((event.clientY - rect.top) / rect.height) * 2 + 1);
  }

  dispose() {
    this._disposed = true;
    this.orbit.dispose();
    this.renderer.dispose();
    this.renderer.domElement.remove();
  }
}
