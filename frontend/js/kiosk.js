// The robot's on-board screen and its four buttons (§5.1), and what its speaker plays, with captions.
import { api, live } from "./client.js";
import { $, el } from "./dom.js";

const COLOURS = ["red", "yellow", "green", "blue"];
const buttons = {};
for (const c of COLOURS) {
  const b = el("button", { type: "button", class: c, id: `btn-${c}`, text: c, "aria-label": `${c} button`,
    onclick: async () => {
      try { await api.post(`/api/kiosk/buttons/${c}`); $("caption").textContent = `(${c} pressed)`; }
      catch (e) { $("caption").textContent = e.status === 429 ? "(slowly, please)" : `(not pressed: ${e.message})`; }
    } });
  buttons[c] = b;
  $("buttons").append(b);
}

let audio = null, music = null, current = "", speechOk = false;
api.get("/api/speech").then((r) => { speechOk = r.espeak_ng; $("sound-info").textContent = speechOk ? "" : "speech as captions only (no espeak-ng)"; });
$("sound").addEventListener("click", () => {
  audio = audio || new AudioContext();
  audio.resume();
  $("sound").textContent = "sound is on";
});

function tone(freqs, seconds, type = "square", gain = 0.12) {
  if (!audio) return null;
  const g = audio.createGain(); g.gain.value = gain; g.connect(audio.destination);
  const t = audio.currentTime;
  const osc = audio.createOscillator(); osc.type = type; osc.connect(g);
  freqs.forEach((f, i) => osc.frequency.setValueAtTime(f, t + (i * seconds) / freqs.length));
  osc.start(t); osc.stop(t + seconds);
  return osc;
}

function stopMusic() { if (music) { clearInterval(music); music = null; } }

const MELODY = [523, 659, 784, 659, 587, 698, 880, 698];
function play(sound) {
  const key = sound ? `${sound.kind}|${sound.playing}|${sound.id}|${sound.started}` : "";
  if (key === current) return;
  current = key;
  stopMusic();
  const cap = $("caption");
  if (!sound) { cap.textContent = ""; return; }
  if (sound.kind === "horn") { cap.textContent = "[horn: please let me pass]"; tone([440, 349, 440, 349], 1.2); }
  else if (sound.kind === "music") {
    cap.textContent = "[music]";
    let i = 0; music = setInterval(() => tone([MELODY[i++ % MELODY.length]], 0.35, "triangle", 0.06), 400);
  } else if (sound.kind === "speech") {
    cap.textContent = sound.text;
    if (audio && sound.clip) new Audio(`/api/speech/${sound.clip}.wav`).play().catch(() => {});
  } else { cap.textContent = `[${sound.playing}]`; if (sound.playing === "chime") tone([880, 1320], 0.5, "sine"); }
}

function show(st) {
  const ob = st.onboard || {};
  $("screen-title").textContent = ob.title || (st.mode === "idle" ? "Welcome! Press a button." : st.ticker);
  $("screen-text").textContent = ob.text || "";
  for (const c of COLOURS) buttons[c].classList.toggle("lit", (ob.lit || []).includes(c));
  play(ob.sound);
}

live({ onState: show, onStatus: (s) => { $("link").textContent = s; } });
