// The 3D view of a stylized result: the character and its clips, the drawings' morph targets, the drawing
// camera as a frustum with the drawing in it. Shared by `drawover view` (main.js) and the editor's 3D pane
// (editor/static/viewer3d.js); the page's import map says where 'three' is.
//
// The drawing camera arrives as drawover's Camera (viewer/scene.py camera_json): T_world_camera looks down its
// -Z with +Y up (three.js's convention too), intrinsics in pixels with y down. Its projection is built from the
// intrinsics exactly (an off-centre principal point included), so looking through it shows what drawover renders.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const BACKGROUND = 0xe4ddcf; // warm paper (not a grey a lit white could be): the drawings' ink multiplies onto it
const LETTERBOX = 0x9a9a9a;
const FRUSTUM = 0xff7a00;
const SIDE = THREE.MathUtils.degToRad(65); // the side view's turn from the drawing camera's line of sight

/** The clip frame rate from its key spacing (the smallest step of its first track), for a file without a shot. */
function keyRate(clip) {
  let step = Infinity;
  for (const track of clip.tracks) {
    const t = track.times;
    for (let i = 1; i < t.length; i++) if (t[i] - t[i - 1] > 1e-6) step = Math.min(step, t[i] - t[i - 1]);
    if (step < Infinity) break;
  }
  return step < Infinity ? 1 / step : 24;
}

/** A three.js camera with drawover camera `c`'s pose and exact projection, its far plane at `far`. */
export function drawingCamera(c, far) {
  const f = Math.max(far, c.znear * 2);
  const cam = c.orthographic ? new THREE.OrthographicCamera() : new THREE.PerspectiveCamera();
  const T = new THREE.Matrix4().fromArray(c.T_world_camera.flat()).transpose(); // rows -> column-major
  cam.matrixAutoUpdate = false;
  cam.matrix.copy(T);
  cam.matrixWorld.copy(T);
  cam.matrixWorldInverse.copy(T).invert();
  cam.userData.drawover = c;
  cam.userData.far = f;
  setProjection(cam);
  return cam;
}

/** Write the intrinsics' projection into `cam` (three's updateProjectionMatrix would replace it by a plain one). */
function setProjection(cam) {
  const { width: W, height: H, fx, fy, cx, cy, orthographic } = cam.userData.drawover;
  const n = cam.userData.drawover.znear, f = cam.userData.far;
  const P = cam.projectionMatrix;
  if (orthographic) {
    P.set(2 * fx / W, 0, 0, 2 * cx / W - 1,
      0, 2 * fy / H, 0, 1 - 2 * cy / H,
      0, 0, -2 / (f - n), -(f + n) / (f - n),
      0, 0, 0, 1);
  } else {
    P.set(2 * fx / W, 0, 1 - 2 * cx / W, 0,
      0, 2 * fy / H, 2 * cy / H - 1, 0,
      0, 0, -(f + n) / (f - n), -2 * f * n / (f - n),
      0, 0, -1, 0);
  }
  cam.projectionMatrixInverse.copy(P).invert();
}

/** The world corners of the drawing camera's image at `depth` in front of it (pixels (0,0), (W,0), (W,H), (0,H)). */
function imageCorners(cam, depth) {
  const { width: W, height: H, fx, fy, cx, cy, orthographic } = cam.userData.drawover;
  const s = orthographic ? 1 : depth;
  return [[0, 0], [W, 0], [W, H], [0, H]].map(([x, y]) =>
    new THREE.Vector3((x - cx) / fx * s, -(y - cy) / fy * s, -depth).applyMatrix4(cam.matrixWorld));
}

/** A quad showing a drawing at `depth` in the camera's image plane; white paper vanishes (multiplied). */
function drawingPlane(cam, depth, url, anisotropy) {
  const [a, b, c, d] = imageCorners(cam, depth);
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute([a, b, c, d].flatMap((p) => p.toArray()), 3));
  geometry.setAttribute('uv', new THREE.Float32BufferAttribute([0, 1, 1, 1, 1, 0, 0, 0], 2));
  geometry.setIndex([0, 3, 2, 0, 2, 1]);
  const material = new THREE.MeshBasicMaterial({ side: THREE.DoubleSide, transparent: true, depthWrite: false,
    blending: THREE.MultiplyBlending, premultipliedAlpha: true });
  new THREE.TextureLoader().load(url, (tex) => {
    tex.colorSpace = THREE.SRGBColorSpace;
    tex.anisotropy = anisotropy; // thin strokes stay dark when the plane is seen at a slant
    material.map = tex;
    material.needsUpdate = true;
  });
  const mesh = new THREE.Mesh(geometry, material);
  mesh.renderOrder = 10;
  mesh.visible = false;
  return mesh;
}

/** Lights, the character (at `root`), a ground grid; its bounding box's centre and radius. */
function stage(scene, root) {
  scene.background = new THREE.Color(BACKGROUND);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a8a, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(1, 2, 1.5);
  scene.add(sun);
  scene.add(root);
  root.updateMatrixWorld(true);
  const box = new THREE.Box3().setFromObject(root, true);
  const center = box.getCenter(new THREE.Vector3());
  const radius = Math.max(box.getSize(new THREE.Vector3()).length() / 2, 1e-3);
  const grid = new THREE.GridHelper(radius * 6, 12, 0x8c8c8c, 0xb4b4b4);
  grid.position.set(center.x, box.min.y, center.z);
  scene.add(grid);
  return { center, radius, grid };
}

/**
 * The character's morph targets by name (one name may be on several meshes), each on or off.
 * A target turned off is drawn at weight 0 while the clip plays: zeroed only while its mesh is drawn, so the
 * mixer's own values stay (it writes a weight only when it changes, and would not write it back).
 */
function morphToggles(root) {
  const meshes = [];
  root.traverse((o) => { if (o.isMesh && o.morphTargetDictionary) meshes.push(o); });
  const targets = [...new Set(meshes.flatMap((m) => Object.keys(m.morphTargetDictionary)))];
  const enabled = new Map(targets.map((t) => [t, true]));
  for (const m of meshes) {
    const saved = [];
    m.onBeforeRender = () => {
      saved.length = 0;
      for (const [name, on] of enabled) {
        const i = m.morphTargetDictionary[name];
        if (!on && i !== undefined) { saved.push([i, m.morphTargetInfluences[i]]); m.morphTargetInfluences[i] = 0; }
      }
    };
    m.onAfterRender = () => { for (const [i, w] of saved) m.morphTargetInfluences[i] = w; };
  }
  return { meshes, targets, enabled };
}

/** The drawing camera (the shot's, else the file's own first camera), its frustum, and the drawings in it. */
function cameraParts(scene, gltf, info, center, radius, opts, renderer) {
  let drawCam = null, camSource = null, helper = null;
  const planes = [];
  if (info.camera) {
    const T = new THREE.Matrix4().fromArray(info.camera.T_world_camera.flat()).transpose();
    drawCam = drawingCamera(info.camera, new THREE.Vector3().setFromMatrixPosition(T).distanceTo(center) + radius);
    camSource = 'the shot';
  } else if (gltf.cameras && gltf.cameras.length) {
    drawCam = gltf.cameras[0];
    drawCam.updateMatrixWorld(true);
    camSource = `the file's camera ${drawCam.name || 0}`;
  }
  if (!drawCam) return { drawCam, camSource, helper, planes };
  helper = new THREE.CameraHelper(drawCam);
  const c = new THREE.Color(FRUSTUM);
  helper.setColors(c, c, new THREE.Color(0x0090ff), c, new THREE.Color(0x505050));
  if (drawCam.userData.drawover) setProjection(drawCam); // the helper's constructor reset it
  helper.update();
  scene.add(helper);
  if (!drawCam.userData.drawover || !opts.drawingUrl) return { drawCam, camSource, helper, planes };
  const depth = -center.clone().applyMatrix4(drawCam.matrixWorldInverse).z; // the character's depth
  (info.drawings || []).forEach((d, i) => {
    if (!d.image) return;
    const plane = drawingPlane(drawCam, depth, opts.drawingUrl(i, d), renderer.capabilities.getMaxAnisotropy());
    plane.userData.frame = d.frame;
    planes.push(plane);
    scene.add(plane);
  });
  return { drawCam, camSource, helper, planes };
}

/**
 * Show the glb at `url` in `canvas`.
 *
 * @param {HTMLCanvasElement} canvas
 * @param {object} opts
 *   url: the .glb; scene: {camera, first_frame, fps, drawings: [{frame, name, image}]} (viewer/scene.py as_json);
 *   drawingUrl(i, drawing): the drawing's image; onChange(viewer): after every change of frame, clip or toggle.
 * @returns {Promise<object>} the viewer (see the returned object's methods).
 */
export async function createViewer(canvas, opts) {
  const info = opts.scene || {};
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  const scene = new THREE.Scene();
  const gltf = await new GLTFLoader().loadAsync(opts.url);
  const root = gltf.scene;
  const { center, radius, grid } = stage(scene, root);

  const { meshes, targets, enabled } = morphToggles(root);

  const { drawCam, camSource, helper, planes } = cameraParts(scene, gltf, info, center, radius, opts, renderer);

  const view = new THREE.PerspectiveCamera(35, 1, radius / 100, radius * 200);
  const controls = new OrbitControls(view, canvas);
  controls.enableDamping = false;
  function resetView() {
    // from the side of the line from the drawing camera to the character (the drawing seen at a slant), far
    // enough to see both
    const eye = drawCam ? new THREE.Vector3().setFromMatrixPosition(drawCam.matrixWorld) : center.clone();
    const mid = eye.clone().add(center).multiplyScalar(0.5);
    let dir = new THREE.Vector3().subVectors(center, eye).applyAxisAngle(new THREE.Vector3(0, 1, 0), SIDE).setY(0);
    if (dir.lengthSq() < 1e-12) dir.set(1, 0, 1);
    dir.normalize().add(new THREE.Vector3(0, 0.35, 0)).normalize();
    const half = eye.distanceTo(center) / 2 + radius;
    view.position.copy(mid).addScaledVector(dir, 1.15 * half / Math.tan(THREE.MathUtils.degToRad(view.fov / 2)));
    controls.target.copy(mid);
    controls.update();
  }
  resetView();

  const mixer = new THREE.AnimationMixer(root);
  const clips = gltf.animations;
  // the newest stylize: 'stylized', or 'stylized_2' ... when a stylized file was stylized again (it comes last)
  const newest = clips.filter((c) => /^stylized(_\d+)?$/.test(c.name)).pop() || null;
  let clip = null, action = null, fps = 24, nFrames = 1, first = 0, key = 0, playing = false, through = false;
  let drawingsOn = true;

  function frameLabel(k = key) { return k + first; }

  function apply() {
    if (action) mixer.setTime(Math.min(key / fps, clip.duration));
    for (const p of planes) p.visible = drawingsOn && p.userData.frame === frameLabel(); // at its frame only
    if (opts.onChange) opts.onChange(viewer);
  }

  function setClip(name) {
    const next = clips.find((c) => c.name === name) || null;
    if (action) action.stop();
    clip = next;
    action = clip ? mixer.clipAction(clip) : null;
    if (action) action.play();
    // stylize's clip starts at the shot's first frame; the others are the source clips, numbered from 0
    const stylized = !!clip && clip === newest;
    fps = info.fps || (clip ? keyRate(clip) : 24); // drawover numbers every clip's frames at the shot's rate
    first = stylized ? (info.first_frame || 0) : 0;
    nFrames = clip ? Math.max(1, Math.round(clip.duration * fps) + 1) : 1;
    key = Math.min(key, nFrames - 1);
    apply();
  }

  function resize() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * renderer.getPixelRatio()) || canvas.height !== Math.round(h * renderer.getPixelRatio())) {
      renderer.setSize(w, h, false);
    }
    view.aspect = w / Math.max(h, 1);
    view.updateProjectionMatrix();
  }

  /** The canvas rectangle (CSS px) the drawing camera's image fills when looking through it. */
  function throughRect() {
    const { width: W, height: H } = drawCam.userData.drawover || { width: 4, height: 3 };
    const w = canvas.clientWidth, h = canvas.clientHeight;
    const s = Math.min(w / W, h / H);
    return { x: (w - W * s) / 2, y: (h - H * s) / 2, width: W * s, height: H * s };
  }

  function render() {
    resize();
    if (through && drawCam) {
      const r = throughRect();
      const h = canvas.clientHeight;
      renderer.setScissorTest(false);
      renderer.setClearColor(LETTERBOX);
      renderer.clear();
      renderer.setViewport(r.x, h - r.y - r.height, r.width, r.height);
      renderer.setScissor(r.x, h - r.y - r.height, r.width, r.height);
      renderer.setScissorTest(true);
      const hidden = helper.visible;
      helper.visible = false;
      for (const p of planes) p.material.depthTest = false; // through the camera the drawing lies over it all
      renderer.render(scene, drawCam);
      helper.visible = hidden;
      renderer.setScissorTest(false);
    } else {
      for (const p of planes) p.material.depthTest = true; // from the side it sits at the character's depth
      renderer.setViewport(0, 0, canvas.clientWidth, canvas.clientHeight);
      renderer.render(scene, view);
    }
  }

  let last = performance.now();
  let frames = 0;
  function loop(now) {
    if (playing && clip) {
      const step = Math.floor((now - last) * fps / 1000);
      if (step > 0) {
        key = (key + step) % nFrames;
        last += step * 1000 / fps;
        apply();
      }
    } else {
      last = now;
    }
    render();
    frames += 1;
    raf = requestAnimationFrame(loop);
  }
  let raf = requestAnimationFrame(loop);

  const viewer = {
    clips: clips.map((c) => c.name),
    stylizedClip: newest ? newest.name : null,
    targets,
    drawings: info.drawings || [],
    hasCamera: !!drawCam,
    cameraSource: camSource,
    get clip() { return clip ? clip.name : null; },
    get frame() { return frameLabel(); },
    get key() { return key; },
    get nFrames() { return nFrames; },
    get firstFrame() { return first; },
    get fps() { return fps; },
    get playing() { return playing; },
    get through() { return through; },
    get framesDrawn() { return frames; },
    setClip,
    /** Go to key `k` of the clip (0 .. nFrames-1). */
    setKey(k) { key = Math.max(0, Math.min(nFrames - 1, Math.round(k))); apply(); },
    /** Go to frame `f` as labelled (the shot's frame for the stylized clip). */
    setFrame(f) { this.setKey(f - first); },
    play() { playing = true; last = performance.now(); if (opts.onChange) opts.onChange(viewer); },
    pause() { playing = false; if (opts.onChange) opts.onChange(viewer); },
    isTargetOn(name) { return enabled.get(name) === true; },
    setTarget(name, on) { if (enabled.has(name)) { enabled.set(name, !!on); apply(); } },
    /** The weight morph target `name` is drawn with now (its first mesh's): the clip's, or 0 when turned off. */
    weight(name) {
      const m = meshes.find((x) => x.morphTargetDictionary[name] !== undefined);
      return m && enabled.get(name) ? m.morphTargetInfluences[m.morphTargetDictionary[name]] : 0;
    },
    /** Show each drawing in the frustum, at the character's depth, at its frame (true by default). */
    showDrawings(on) { drawingsOn = !!on; apply(); },
    get drawingsShown() { return planes.some((p) => p.visible); },
    showGrid(on) { grid.visible = !!on; },
    showFrustum(on) { if (helper) helper.visible = !!on; },
    get frustumShown() { return !!(helper && helper.visible); },
    /** Look through the drawing camera (true) or orbit (false). */
    setThrough(on) { through = !!on && !!drawCam; controls.enabled = !through; if (opts.onChange) opts.onChange(viewer); },
    throughRect: () => (drawCam ? throughRect() : null),
    resetView() { resetView(); through = false; controls.enabled = true; if (opts.onChange) opts.onChange(viewer); },
    dispose() {
      cancelAnimationFrame(raf);
      controls.dispose();
      renderer.dispose();
    },
  };
  setClip((newest || clips[clips.length - 1] || {}).name || null);
  return viewer;
}
