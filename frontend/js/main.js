// The one page (§5.2, monitoring and control together): map, selection, queue, cameras, ticker, exhibit text.
import { api, live } from "./client.js";
import { $ } from "./dom.js";
import { MapView } from "./map.js";
import { SelectView } from "./select.js";
import { QueueView } from "./queue.js";
import { TickerView } from "./ticker.js";
import { ExhibitView } from "./exhibit.js";
import { CamerasView } from "./cameras.js";

const museum = await api.get("/api/museum");
$("museum").textContent = museum.name;
let select = null;
const map = new MapView($("map"), museum, { onPick: (p) => select.toggle(p.exhibit, p.viewpoint) });
select = new SelectView($("select-view"), museum.exhibits, map);
const queue = new QueueView($("queue"));
const ticker = new TickerView($("ticker"));
const exhibit = new ExhibitView($("exhibit"));
new CamerasView($("cameras"));

function show(st) {
  map.setState(st);
  queue.update(st.queue, st.current);
  ticker.update(st.ticker);
  exhibit.update(st.current);
  $("mode").textContent = st.mode;
  $("mode").dataset.seq = String(st.seq);
}

live({
  onState: show,
  onEvent: (ev) => {
    ticker.update(ev.ticker);
    exhibit.update(ev.current);
    $("last-event").textContent = ev.event === "arrived" && ev.current ? `arrived at ${ev.current.name}` :
      ev.event === "left" && ev.current ? `leaving ${ev.current.name}` : ev.event;
  },
  onStatus: (s) => { $("link").textContent = s; },
});
