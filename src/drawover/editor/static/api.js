// Talking to the editor server: JSON in, JSON (or an error message) out.

// ``superseded``: the server dropped this request for a newer one of the same kind (the newer answer counts).
export class ApiError extends Error {
  constructor(status, message, superseded = false) {
    super(message);
    this.status = status;
    this.superseded = superseded;
  }
}

async function parse(res) {
  const type = res.headers.get("content-type") || "";
  const body = type.includes("application/json") ? await res.json() : await res.text();
  if (!res.ok) {
    const msg = body && body.error ? body.error : `the server answered ${res.status}`;
    throw new ApiError(res.status, msg, !!(body && body.superseded));
  }
  return body;
}

export async function get(path) {
  return parse(await fetch(path, { cache: "no-store" }));
}

export async function send(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["content-type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  return parse(await fetch(path, init));
}

export async function upload(path, file) {
  const form = new FormData();
  form.append("file", file, file.name || "drawing.png");
  return parse(await fetch(path, { method: "POST", body: form }));
}

// At most one request of a kind in flight; while one runs only the newest waiting call is kept.
// Drags send many updates: this keeps the picture following the pointer without a queue building up.
export class Coalescer {
  constructor(fn) {
    this.fn = fn;
    this.running = null;
    this.waiting = null;
  }
  push(...args) {
    if (this.running) {
      this.waiting = args;
      return this.running;
    }
    this.running = (async () => {
      try {
        let next = args;
        while (next) {
          this.waiting = null;
          await this.fn(...next);
          next = this.waiting;
        }
      } finally {
        this.running = null;
      }
    })();
    return this.running;
  }
  async flush() {
    while (this.running) await this.running;
  }
}

export function gestureId() {
  return `g${Date.now().toString(36)}${Math.random().toString(36).slice(2, 8)}`;
}

// Clicks handled one after another in the order they were made: a click made while the previous one still waits
// for the server is queued, never dropped or taken for another kind of click. ``push`` returns at once.
export class ClickQueue {
  constructor(onError) {
    this.chain = Promise.resolve();
    this.pending = 0;
    this.onError = onError;
  }
  push(fn) {
    this.pending++;
    this.chain = this.chain
      .then(fn)
      .catch((err) => this.onError(err))
      .finally(() => {
        this.pending--;
      });
    return this.chain;
  }
  async flush() {
    await this.chain;
  }
}
