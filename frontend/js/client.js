// The one client of web_position: the live WebSocket (/ws/live, every 0.3 s plus events) and the REST API.

export class ApiError extends Error {
  constructor(status, body) {
    super((body && (body.detail && typeof body.detail === "string" ? body.detail : body.error)) || `HTTP ${status}`);
    this.status = status;
    this.body = body;
  }
}

let operatorToken = "";
export function setOperatorToken(t) { operatorToken = t || ""; }

async function call(method, path, body) {
  const headers = {};
  if (body !== undefined) headers["content-type"] = "application/json";
  if (operatorToken) headers["x-operator-token"] = operatorToken;
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch { data = null; }
  if (!r.ok) throw new ApiError(r.status, data);
  return data;
}

export const api = {
  get: (p) => call("GET", p),
  post: (p, b) => call("POST", p, b === undefined ? {} : b),
  put: (p, b) => call("PUT", p, b),
  del: (p) => call("DELETE", p),
};

// Live feed: calls onState(state) for every update and onEvent(ev) for arrivals; reconnects with backoff.
export function live({ onState, onEvent, onStatus }) {
  let ws = null, delay = 500, stopped = false, pinger = null;
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws/live";
  function open() {
    ws = new WebSocket(url);
    ws.onopen = () => {
      delay = 500;
      onStatus && onStatus("live");
      pinger = setInterval(() => { if (ws.readyState === 1) ws.send('{"type":"ping"}'); }, 20000);
    };
    ws.onmessage = (m) => {
      let msg;
      try { msg = JSON.parse(m.data); } catch { return; }
      if (msg.type === "state") onState && onState(msg);
      else if (msg.type === "event") onEvent && onEvent(msg);
    };
    ws.onclose = () => {
      clearInterval(pinger);
      onStatus && onStatus("reconnecting");
      if (!stopped) setTimeout(open, delay);
      delay = Math.min(delay * 2, 10000);
    };
  }
  open();
  return { close() { stopped = true; if (ws) ws.close(); } };
}
