// `drawover view`: ask the server what it shows, then mount the shared viewer (panel3d.js) on the page.

import { mountViewer } from './panel3d.js';

async function start() {
  const root = document.getElementById('viewer');
  const answer = await fetch('/api/scene', { credentials: 'same-origin' });
  const body = await answer.json().catch(() => ({}));
  if (!answer.ok) {
    root.textContent = body.error || `the viewer answered ${answer.status}`;
    root.className = 'v3d-refused';
    return;
  }
  document.getElementById('file-name').textContent = body.name;
  document.title = `${body.name} — drawover view`;
  window.drawoverViewer = await mountViewer(root, {
    url: '/api/model.glb',
    scene: body,
    drawingUrl: (i) => `/api/drawings/${i}`,
  });
}

window.viewerReady = start();
