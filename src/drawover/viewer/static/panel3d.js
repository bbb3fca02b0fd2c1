// The viewer's controls around a scene3d.js view: clip menu, play/pause, frame slider, one checkbox per morph
// target (its weight beside it), the drawing camera's frustum and "look through it". Shared by `drawover view`
// and the editor's 3D pane: mountViewer(root, opts) fills `root` and resolves to the viewer.

import { createViewer } from './scene3d.js';

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

/**
 * Build the viewer's page parts in `root` and load the file.
 *
 * @param {HTMLElement} root - emptied and filled
 * @param {object} opts - as createViewer's (url, scene, drawingUrl)
 * @returns {Promise<object>} the viewer
 */
export async function mountViewer(root, opts) {
  root.replaceChildren();
  root.classList.add('v3d');
  const canvas = el('canvas', { class: 'v3d-canvas', 'aria-label': '3D view of the character' });
  const clipMenu = el('select', { class: 'v3d-clip', 'aria-label': 'clip' });
  const playBtn = el('button', { class: 'v3d-play', type: 'button', text: 'Play' });
  const slider = el('input', { class: 'v3d-frame', type: 'range', min: '0', max: '0', step: '1', value: '0',
    'aria-label': 'frame', list: 'v3d-ticks' });
  const ticks = el('datalist', { id: 'v3d-ticks' });
  const label = el('span', { class: 'v3d-label', text: '' });
  const frustumBox = el('input', { type: 'checkbox', class: 'v3d-frustum', checked: '' });
  const drawingBox = el('input', { type: 'checkbox', class: 'v3d-drawings', checked: '' });
  const throughBtn = el('button', { class: 'v3d-through', type: 'button', text: 'Look through drawing camera' });
  const resetBtn = el('button', { class: 'v3d-reset', type: 'button', text: 'Side view' });
  const targetsBox = el('div', { class: 'v3d-targets' });
  const notes = el('div', { class: 'v3d-notes' });
  const status = el('div', { class: 'v3d-status', text: 'loading…' });
  const bar = el('div', { class: 'v3d-bar' }, clipMenu, playBtn, slider, ticks, label,
    el('label', { title: 'the drawing camera as a frustum' }, frustumBox, ' camera'),
    el('label', { title: 'each drawing in the frustum at its frame' }, drawingBox, ' drawing'), throughBtn, resetBtn);
  const side = el('div', { class: 'v3d-side' }, el('h3', { text: 'Morph targets (drawover_fNNNN: the drawings)' }), targetsBox, notes);
  root.append(el('div', { class: 'v3d-main' }, canvas, status), side, bar);
  for (const line of (opts.scene && opts.scene.notes) || []) notes.append(el('p', { text: line }));

  const rows = new Map();
  function refresh(v) {
    slider.max = String(v.nFrames - 1);
    slider.value = String(v.key);
    label.textContent = `frame ${v.frame}` + (v.drawings.some((d) => d.frame === v.frame) ? ' (drawing)' : '');
    playBtn.textContent = v.playing ? 'Pause' : 'Play';
    throughBtn.textContent = v.through ? 'Orbit' : 'Look through drawing camera';
    clipMenu.value = v.clip || '';
    for (const [name, row] of rows) row.weight.textContent = v.weight(name).toFixed(2);
    ticks.replaceChildren(...v.drawings.map((d) => el('option', { value: String(d.frame - v.firstFrame) })));
  }

  let viewer;
  try {
    viewer = await createViewer(canvas, { ...opts, onChange: (v) => { if (viewer) refresh(v); } });
  } catch (err) {
    status.textContent = `cannot show the file: ${err && err.message ? err.message : err}`;
    status.classList.add('v3d-error');
    throw err;
  }
  status.remove();
  for (const name of viewer.clips) clipMenu.append(el('option', { value: name, text: name }));
  const frameOf = new Map(viewer.drawings.filter((d) => d.name).map((d) => [d.name, d.frame]));
  for (const name of viewer.targets) {
    const box = el('input', { type: 'checkbox', checked: '', 'data-target': name });
    const weight = el('span', { class: 'v3d-weight', text: '' });
    const row = el('div', { class: 'v3d-target' }, el('label', {}, box, ` ${name} `), weight);
    if (frameOf.has(name)) {
      const go = el('button', { type: 'button', class: 'v3d-go', text: `frame ${frameOf.get(name)}` });
      go.addEventListener('click', () => { if (viewer.stylizedClip) viewer.setClip(viewer.stylizedClip); viewer.setFrame(frameOf.get(name)); });
      row.append(go);
    }
    box.addEventListener('change', () => viewer.setTarget(name, box.checked));
    rows.set(name, { box, weight });
    targetsBox.append(row);
  }
  if (!viewer.targets.length) targetsBox.append(el('p', { text: 'this file has no morph targets' }));
  if (!viewer.hasCamera) {
    frustumBox.disabled = true;
    drawingBox.disabled = true;
    throughBtn.disabled = true;
  } else if (viewer.cameraSource) {
    notes.append(el('p', { text: `frustum: ${viewer.cameraSource}` }));
  }

  clipMenu.addEventListener('change', () => viewer.setClip(clipMenu.value));
  playBtn.addEventListener('click', () => (viewer.playing ? viewer.pause() : viewer.play()));
  slider.addEventListener('input', () => {
    const k = Number(slider.value); // read first: pausing refreshes the slider to the current frame
    viewer.pause();
    viewer.setKey(k);
  });
  frustumBox.addEventListener('change', () => viewer.showFrustum(frustumBox.checked));
  drawingBox.addEventListener('change', () => viewer.showDrawings(drawingBox.checked));
  throughBtn.addEventListener('click', () => viewer.setThrough(!viewer.through));
  resetBtn.addEventListener('click', () => viewer.resetView());
  root.addEventListener('keydown', (e) => {
    if (e.target instanceof HTMLInputElement && e.target.type !== 'range') return;
    if (e.key === ' ') { e.preventDefault(); playBtn.click(); }
  });
  refresh(viewer);
  return viewer;
}
