// The 3D view: the motion's skeleton (world positions from the motion JSON, Z up, metres), a floor
// grid, trails of the end joints and the take's cameras as frusta, with orbit controls. It renders
// when the clock's frame or the orbit changes, and says the frame it drew in `data-frame`.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { h } from './dom.js';

const TRAIL = 45; // frames of trail behind each end joint

export class SkeletonView {
  /** @param motion the Orchesis motion JSON; @param cameras camera records of the take */
  constructor(motion, cameras, clock) {
    this.motion = motion;
    this.clock = clock;
    this.fps = motion.fps;
    this.el = h('div', { class: 'scene3d', role: 'img', 'aria-label': '3D skeleton with the cameras; drag to orbit, scroll to zoom', dataset: { frame: '-1', wanted: '0' } });
    const joints = motion.skeleton.joints;
    this.parents = joints.map((j) => j.parent);
    const hasChild = new Set(this.parents.filter((p) => p !== null));
    this.ends = joints.map((_, i) => i).filter((i) => !hasChild.has(i));

    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    } catch (e) {
      this.el.append(h('p', { class: 'muted' }, `3D view unavailable: ${e.message}`));
      this.el.dataset.error = 'webgl';
      this.unsub = clock.on(() => { this.el.dataset.frame = String(this.frameAt(clock.time)); this.el.dataset.wanted = this.el.dataset.frame; });
      this.el.dataset.frame = String(this.frameAt(clock.time));
      return;
    }
    this.renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
    this.el.append(this.renderer.domElement);
    const scene = (this.scene = new THREE.Scene());
    scene.background = new THREE.Color(0x14161b);
    this.camera = new THREE.PerspectiveCamera(45, 4 / 3, 0.05, 200);
    this.camera.up.set(0, 0, 1);
    const grid = new THREE.GridHelper(10, 20, 0x6c757d, 0x343a40);
    grid.rotation.x = Math.PI / 2; // the grid lies in the XY plane: Z is up
    scene.add(grid);
    scene.add(new THREE.AxesHelper(0.5));

    const n = joints.length;
    this.jointGeom = new THREE.BufferGeometry();
    this.jointGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(n * 3), 3));
    scene.add(new THREE.Points(this.jointGeom, new THREE.PointsMaterial({ color: 0xffd166, size: 0.05 })));
    const bones = this.parents.filter((p) => p !== null).length;
    this.boneGeom = new THREE.BufferGeometry();
    this.boneGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bones * 6), 3));
    scene.add(new THREE.LineSegments(this.boneGeom, new THREE.LineBasicMaterial({ color: 0xf1faee })));
    this.trails = this.ends.map((j, k) => {
      const g = new THREE.BufferGeometry();
      g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(TRAIL * 3), 3));
      const color = new THREE.Color().setHSL((k / Math.max(1, this.ends.length)) * 0.9, 0.8, 0.6);
      scene.add(new THREE.Line(g, new THREE.LineBasicMaterial({ color })));
      return { joint: j, geom: g };
    });
    for (const cam of cameras) scene.add(frustum(cam));

    // Look at the performer from the front-left, a few metres away.
    const c = this.centre(0);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(c.x, c.y, c.z);
    this.camera.position.set(c.x + 2.0, c.y - 2.8, c.z + 0.9);
    this.controls.update();
    this.controls.addEventListener('change', () => this.render());
    this.resize = new ResizeObserver(() => { if (this.el.clientWidth !== this.width) this.fit(); });
    this.resize.observe(this.el);
    this.unsub = clock.on(() => this.update());
    this.drawn = -1;
    this.fit();
  }

  frameAt(t) {
    return Math.max(0, Math.min(this.motion.frames.length - 1, Math.floor(t * this.fps + 1e-6)));
  }

  centre(f) {
    const ps = this.motion.frames[f].positions.filter(Boolean);
    const s = ps.reduce((a, p) => [a[0] + p[0], a[1] + p[1], a[2] + p[2]], [0, 0, 0]);
    const k = Math.max(1, ps.length);
    return new THREE.Vector3(s[0] / k, s[1] / k, s[2] / k);
  }

  fit() {
    const w = this.el.clientWidth || 480;
    this.width = this.el.clientWidth;
    const hgt = Math.max(280, Math.round(w * 0.62));
    this.renderer.setSize(w, hgt, true);
    this.camera.aspect = w / hgt;
    this.camera.updateProjectionMatrix();
    this.drawn = -1;
    this.update();
  }

  update() {
    const f = this.frameAt(this.clock.time);
    this.el.dataset.wanted = String(f);
    if (f !== this.drawn) this.pose(f);
    this.render();
  }

  pose(f) {
    const frame = this.motion.frames[f].positions;
    const jp = this.jointGeom.attributes.position.array;
    frame.forEach((p, i) => { if (p) jp.set(p, i * 3); });
    this.jointGeom.attributes.position.needsUpdate = true;
    const bp = this.boneGeom.attributes.position.array;
    let k = 0;
    this.parents.forEach((p, i) => {
      if (p === null) return;
      const a = frame[p] || frame[i];
      const b = frame[i] || a;
      if (a && b) { bp.set(a, k); bp.set(b, k + 3); }
      k += 6;
    });
    this.boneGeom.attributes.position.needsUpdate = true;
    for (const t of this.trails) {
      const arr = t.geom.attributes.position.array;
      let last = null;
      for (let i = 0; i < TRAIL; i++) {
        const src = this.motion.frames[Math.max(0, f - TRAIL + 1 + i)].positions[t.joint] || last;
        if (src) { arr.set(src, i * 3); last = src; }
      }
      t.geom.attributes.position.needsUpdate = true;
      t.geom.computeBoundingSphere();
    }
    this.jointGeom.computeBoundingSphere();
    this.boneGeom.computeBoundingSphere();
    this.drawn = f;
  }

  render() {
    this.renderer.render(this.scene, this.camera);
    this.el.dataset.frame = String(this.drawn);
  }

  dispose() {
    this.unsub();
    if (this.resize) this.resize.disconnect();
    if (this.controls) this.controls.dispose();
    if (this.renderer) { this.renderer.dispose(); this.renderer.forceContextLoss(); }
  }
}

/** A camera as a frustum 0.4 m deep: p_world = R · p_camera + t, OpenCV axes (+z forward, +y down). */
function frustum(cam) {
  const [fx, , cx, , fy, cy] = cam.intrinsics;
  const R = cam.world_from_camera.rotation;
  const t = cam.world_from_camera.translation;
  const d = 0.4;
  const world = ([x, y, z]) => [
    R[0] * x + R[1] * y + R[2] * z + t[0],
    R[3] * x + R[4] * y + R[5] * z + t[1],
    R[6] * x + R[7] * y + R[8] * z + t[2],
  ];
  const corner = (u, v) => world([((u - cx) / fx) * d, ((v - cy) / fy) * d, d]);
  const o = world([0, 0, 0]);
  const c = [corner(0, 0), corner(cam.width, 0), corner(cam.width, cam.height), corner(0, cam.height)];
  const up = world([0, -d * 0.7, d]);
  const pts = [];
  for (let i = 0; i < 4; i++) pts.push(o, c[i], c[i], c[(i + 1) % 4]);
  pts.push(c[0], up, up, c[1]); // a roof on the top edge shows which way is up
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(pts.flat()), 3));
  const group = new THREE.Group();
  group.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0x4cc9f0 })));
  return group;
}
