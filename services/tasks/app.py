"""tasks HTTP: tour requests (the same path as the web's: validated, then enqueued on tasks.request), their
state, the queue and its schedule, and the on-board tours (§4.3, §5.1, §5.2)."""

from __future__ import annotations

import asyncio
import uuid
from typing import Annotated, Any

from fastapi import Body, Depends, FastAPI, Header, Request
from fastapi.responses import JSONResponse

from services.tasks.node import REQUESTS, SETTINGS, TasksNode, TasksSettings, make_node
from shared.errors import Conflict, NotFound, NotReady, OutOfService
from shared.messages import TourRequest
from shared.requests import InvalidRequest, split_key, validate_request, validate_tour
from shared.service import create_service, get_node, load_settings_or_exit

TasksDep = Annotated[TasksNode, Depends(get_node)]
WAIT_S = 5.0


async def _wait_for(node: TasksNode, key: str) -> dict:
    """The node's answer to a request it takes from the stream (it acknowledges only once stored)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + WAIT_S
    while loop.time() < deadline:
        res = node.results.get(key)
        if res is not None:
            return res
        await asyncio.sleep(0.02)
    raise NotReady("the request is queued on tasks.request but not yet stored; ask GET /requests/{id} later")


def _position(node: TasksNode, request_id: str) -> int | None:
    """1 + how many visits come before the request's first open item (None: nothing open)."""
    c = node.control
    rec = c.queue.get(request_id)
    if rec is None:
        return None
    open_keys = [k for k, st in rec.items.items() if st in ("pending", "scheduled", "visiting")]
    if not open_keys:
        return None
    order = ([c.current.action[1]] if c.current is not None else []) + [a[1] for a in c.todo if a[0] == "explain"]
    order += [k for k in c.queue.pending() if k not in order]
    return 1 + min(order.index(k) if k in order else len(order) for k in open_keys)


def _record(node: TasksNode, request_id: str) -> dict:
    # a request repeated under the same Idempotency-Key (a retry after a lost answer) is the first one: the
    # queue keeps that alias in the journal (node.results is gone after a restart)
    rec = node.control.queue.resolve(request_id)
    if rec is None:
        raise NotFound(f"no request {request_id!r}")
    items = []
    for key, st in rec.items.items():
        ex, vp = split_key(key)
        items.append({"exhibit": ex, "viewpoint": vp, "state": st, "reason": rec.reasons.get(key, ""),
                      "done_t": rec.done_t.get(key)})
    return {"id": rec.id, "user": rec.user, "origin": rec.origin, "t": rec.t, "cancelled": rec.cancelled,
            "items": items, "position": _position(node, rec.id)}


def routes(app: FastAPI) -> None:
    @app.post("/requests", tags=["tasks"], status_code=202)
    async def post_request(request: Request, node: TasksDep, body: Annotated[Any, Body()] = None,
                           idempotency_key: Annotated[str | None, Header(max_length=128)] = None) -> JSONResponse:
        """Queue a visitor's request: `{"user": "ada", "items": [{"exhibit": "9", "viewpoint": 3},
        {"exhibit": "crew"}], "origin": "web"}` → 202 with its id and queue position. 422 names the field and
        the reason. The same `Idempotency-Key` again returns the first answer and queues nothing."""
        if not isinstance(body, dict):
            raise InvalidRequest("body", "expected a JSON object {user, items}")
        unknown = set(body) - {"user", "items", "origin"}
        if unknown:
            raise InvalidRequest(sorted(unknown)[0], "unknown field")
        origin = body.get("origin", "web")
        user, items = validate_request(node.museum, body.get("user", ""), body.get("items"), origin)
        if idempotency_key:
            first = node.control.queue.by_key.get(idempotency_key)
            if first is not None:
                return JSONResponse(_answer(node, first, duplicate=True), status_code=202)
        rid = uuid.uuid4().hex
        msg = TourRequest(t=node.clock.now(), kind="add", request_id=rid, user=user, items=items, origin=origin,
                          idempotency_key=idempotency_key or "", source="tasks-http")
        await node.bus.enqueue(REQUESTS, msg)
        res = await _wait_for(node, rid)
        if not res["ok"]:
            if res.get("code") == OutOfService.code:
                raise OutOfService(res["reason"], id=res["id"], reason=res["reason"])
            raise InvalidRequest(res.get("field", "request"), res.get("reason", "refused"))
        return JSONResponse(_answer(node, res["id"], duplicate=res["duplicate"]), status_code=202)

    @app.get("/requests/{request_id}", tags=["tasks"])
    async def get_request(request_id: str, node: TasksDep) -> dict:
        """The request and the state of each item: pending, scheduled, visiting, explained, skipped (with the
        reason) or cancelled."""
        return _record(node, request_id)

    @app.delete("/requests/{request_id}", tags=["tasks"])
    async def delete_request(request_id: str, node: TasksDep) -> dict:
        """Withdraw a request: its items leave the queue unless someone else asked for them too."""
        rid = _record(node, request_id)["id"]            # an alias cancels the request it stands for
        await node.bus.enqueue(REQUESTS, TourRequest(t=node.clock.now(), kind="cancel", request_id=rid,
                                                     source="tasks-http"))
        res = await _wait_for(node, f"cancel:{rid}")
        return {"cancelled": True, "id": rid, "dropped": res.get("dropped", [])}

    @app.get("/queue", tags=["tasks"])
    async def get_queue(node: TasksDep) -> dict:
        """The pending items with who asked for each, and the schedule with its cost, bound and times."""
        c = node.control
        now = node.clock.now()
        pending = []
        for key in c.queue.pending():
            users, ids = c.queue.who(key)
            ex, vp = split_key(key)
            pending.append({"exhibit": ex, "viewpoint": vp, "state": c.queue.state_of(key), "users": users,
                            "request_ids": ids})
        cur, items = c.scheduled(now)
        s = c.schedule
        return {"pending": pending, "current": cur.model_dump() if cur else None,
                "schedule": [i.model_dump() for i in items],
                "schedule_cost": s.cost if s else 0.0, "schedule_bound": s.bound if s else 0.0,
                "exact": s.exact if s else True, "method": s.method if s else "", "mode": c.mode(), "text": c.text,
                "program": c.program, "distances": c.dist_source, "held": c.queue.held}

    @app.post("/pause", tags=["tasks"])
    async def post_pause(node: TasksDep, body: Annotated[Any, Body()] = None) -> dict:
        """The operator's pause (§6, a battery change): `{"reason": "battery change"}`. The queue is kept, no
        item is started (the one in progress ends), new requests get 409 `out_of_service` with the reason."""
        reason = (body or {}).get("reason", "") if isinstance(body, dict) else None
        if reason is None or not isinstance(reason, str) or len(reason) > 80 or set(body) - {"reason"}:
            raise InvalidRequest("reason", "expected {\"reason\": \"...\"} (at most 80 characters)")
        rid = uuid.uuid4().hex
        await node.bus.enqueue(REQUESTS, TourRequest(t=node.clock.now(), kind="pause", request_id=rid,
                                                     reason=reason, origin="operator", source="tasks-http"))
        res = await _wait_for(node, rid)
        return {"paused": True, "reason": res["held"]}

    @app.delete("/pause", tags=["tasks"])
    async def delete_pause(node: TasksDep) -> dict:
        """The pause is over: the kept queue is served."""
        rid = uuid.uuid4().hex
        await node.bus.enqueue(REQUESTS, TourRequest(t=node.clock.now(), kind="resume", request_id=rid,
                                                     origin="operator", source="tasks-http"))
        await _wait_for(node, rid)
        return {"paused": False}

    @app.post("/tours/{name}", tags=["tasks"], status_code=202)
    async def post_tour(name: str, node: TasksDep) -> JSONResponse:
        """Start a museum-file tour (tour1, tour2) for the visitors on board (§5.1); 409 while busy."""
        validate_tour(node.museum, name)
        rid = uuid.uuid4().hex
        await node.bus.enqueue(REQUESTS, TourRequest(t=node.clock.now(), kind="tour", request_id=rid, tour=name,
                                                     origin="operator", source="tasks-http"))
        res = await _wait_for(node, rid)
        if not res["ok"]:
            raise Conflict(res.get("reason", "busy"))
        return JSONResponse({"tour": name, "exhibits": list(node.museum.tours[name]), "id": rid}, status_code=202)


def _answer(node: TasksNode, request_id: str, duplicate: bool) -> dict:
    rec = node.control.queue.get(request_id)
    return {"id": request_id, "position": _position(node, request_id), "duplicate": duplicate,
            "items": [{"exhibit": split_key(k)[0], "viewpoint": split_key(k)[1], "state": st}
                      for k, st in (rec.items.items() if rec else [])]}


def create_app(settings: TasksSettings | None = None, **kw) -> FastAPI:
    return create_service("tasks", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="tasks: GOLOG/GOLEX task control, tour requests and scheduling (§4.3)", **kw)


app = create_app()
