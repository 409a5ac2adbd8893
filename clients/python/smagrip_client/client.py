"""The REST client and the telemetry stream.

Everything here is synchronous: a lab script reads top to bottom. Waiting
never busy-polls: a job is waited for with the daemon's long-poll
(``GET /grasp-jobs/{id}?wait_s=``), a temperature on the telemetry WebSocket.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Optional, Union
from urllib.parse import quote, urlsplit, urlunsplit

import httpx
from websockets.sync.client import connect as ws_connect

from .models import GraspJob, Run, Sample, Spring, Status

DEFAULT_URL = "http://127.0.0.1:8080"
# The daemon's longest long-poll is 300 s; shorter chunks survive proxies that cut idle requests.
_WAIT_CHUNK_S = 60.0


class SmagripError(Exception):
    """A 4xx/5xx from the daemon: ``status``, ``code``, ``field`` (the offending input, if any), ``message``."""

    def __init__(self, status: int, code: str, message: str, field: Optional[str] = None):
        super().__init__(f"{status} {code}: {message}" + (f" (field {field})" if field else ""))
        self.status = status
        self.code = code
        self.message = message
        self.field = field


class Client:
    """A daemon at ``url`` (default ``$SMAGRIP_URL`` or http://127.0.0.1:8080).

    ``token`` defaults to ``$SMAGRIP_TOKEN``; it is sent as a bearer token, which
    the daemon requires for changes and the WebSocket when it has one.
    """

    def __init__(
        self,
        url: Optional[str] = None,
        token: Optional[str] = None,
        timeout_s: float = 10.0,
    ):
        self.url = (url or os.environ.get("SMAGRIP_URL") or DEFAULT_URL).rstrip("/")
        self.token = token if token is not None else os.environ.get("SMAGRIP_TOKEN") or None
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        self._timeout_s = timeout_s
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ---- plumbing ---------------------------------------------------------------

    def _request(
        self,
        method: str,
        path: str,
        body: Any = None,
        params: Optional[dict[str, Any]] = None,
        timeout_s: Optional[float] = None,
    ) -> httpx.Response:
        # Changes must carry a JSON content type, even without a body (the daemon's CSRF rule).
        headers = {"content-type": "application/json"} if method != "GET" else {}
        content = json.dumps(body) if body is not None else None
        r = self._http.request(
            method,
            path,
            content=content,
            headers=headers,
            params=params,
            timeout=timeout_s if timeout_s is not None else self._timeout_s,
        )
        if r.status_code >= 400:
            try:
                e = r.json()["error"]
                raise SmagripError(r.status_code, e.get("code", "?"), e.get("message", r.text), e.get("field"))
            except (ValueError, KeyError, TypeError):
                raise SmagripError(r.status_code, "http", r.text) from None
        return r

    def _json(self, method: str, path: str, body: Any = None, **kw: Any) -> Any:
        r = self._request(method, path, body, **kw)
        return r.json() if r.content else None

    # ---- control ----------------------------------------------------------------

    def status(self) -> Status:
        return Status.from_json(self._json("GET", "/api/v1/status"))

    def springs(self) -> list[Spring]:
        """Every spring of the gripper, in order (one named ``default`` without ``[[springs]]``)."""
        return [Spring.from_json(s) for s in self._json("GET", "/api/v1/springs")]

    def spring(self, name: str) -> Spring:
        return Spring.from_json(self._json("GET", f"/api/v1/springs/{quote(name, safe='')}"))

    @staticmethod
    def _scope(spring: Optional[str]) -> str:
        """The path prefix of every spring (``None``) or of one."""
        return "/api/v1" if spring is None else f"/api/v1/springs/{quote(spring, safe='')}"

    def set_setpoint(self, temp_c: float, spring: Optional[str] = None) -> None:
        """Regulate every spring (or the one named) at ``temp_c`` (°C); 409 while a grasp job
        owns the setpoints."""
        self._json("PUT", f"{self._scope(spring)}/setpoint", {"temp_c": temp_c})

    def idle(self, spring: Optional[str] = None) -> None:
        """No setpoint (every spring, or the one named): heater off, fan until cool."""
        self._json("DELETE", f"{self._scope(spring)}/setpoint")

    def set_controller(self, kind: str, spring: Optional[str] = None) -> dict[str, Any]:
        """``dqn``, ``mpc``, ``pid`` or ``bangbang``, for every spring or the one named."""
        return self._json("PUT", f"{self._scope(spring)}/controller", {"kind": kind})

    def clear_faults(self) -> list[dict[str, Any]]:
        return self._json("POST", "/api/v1/faults/clear")["cleared"]

    def wait_settled(
        self,
        temp_c: float,
        band_c: float = 0.5,
        samples: int = 5,
        timeout_s: float = 300.0,
        spring: Optional[str] = None,
    ) -> Sample:
        """Block until ``samples`` consecutive telemetry samples of every spring (or of the one
        named) are within ±``band_c`` of ``temp_c`` at that setpoint (the grasp procedure's
        rule) and return the last; ``TimeoutError`` after ``timeout_s`` wall seconds,
        ``SmagripError`` if a spring faults."""
        names = [spring] if spring is not None else [s.name for s in self.springs()]
        inside = {n: 0 for n in names}
        deadline = time.monotonic() + timeout_s
        with self.stream() as events:
            for event in events.iter(deadline=deadline):
                if event.get("type") != "sample":
                    continue
                s = Sample.from_json(event)
                if s.spring not in inside:
                    continue
                if s.state == "fault":
                    raise SmagripError(409, "fault", f"spring {s.spring} faulted: {event.get('faults')}")
                ok = s.temp_c is not None and abs(s.temp_c - temp_c) <= band_c and s.setpoint_c == temp_c
                inside[s.spring] = inside[s.spring] + 1 if ok else 0
                if all(k >= samples for k in inside.values()):
                    return s
        raise TimeoutError(f"not settled at {temp_c} °C within {timeout_s} s")

    # ---- grasp jobs -------------------------------------------------------------

    def grasp_objects(self) -> list[dict[str, Any]]:
        return self._json("GET", "/api/v1/grasp-objects")

    def submit_grasp_job(
        self,
        object: Union[str, dict[str, Any]],
        start_c: Optional[float] = None,
        step_c: Optional[float] = None,
        hold_s: Optional[float] = None,
        max_c: Optional[float] = None,
        after_job: Optional[str] = None,
    ) -> GraspJob:
        """Queue the paper's procedure for a catalog object (its name) or a custom one
        (``{"name", "mass_g", "friction", "crush_force_n"?}``). ``hold_s`` is engine
        seconds (wall seconds × the daemon's speed). ``after_job``: ``idle`` or ``hold``."""
        spec: dict[str, Any] = {"object": {"name": object} if isinstance(object, str) else object}
        for k, v in (("start_c", start_c), ("step_c", step_c), ("hold_s", hold_s), ("max_c", max_c), ("after_job", after_job)):
            if v is not None:
                spec[k] = v
        return GraspJob.from_json(self._json("POST", "/api/v1/grasp-jobs", spec))

    def grasp_job(self, job_id: int) -> GraspJob:
        return GraspJob.from_json(self._json("GET", f"/api/v1/grasp-jobs/{job_id}"))

    def grasp_jobs(self, limit: int = 100, before: Optional[int] = None) -> list[GraspJob]:
        params: dict[str, Any] = {"limit": limit}
        if before is not None:
            params["before"] = before
        return [GraspJob.from_json(j) for j in self._json("GET", "/api/v1/grasp-jobs", params=params)]

    def wait_grasp_job(self, job_id: int, timeout_s: Optional[float] = None) -> GraspJob:
        """Block until the job is final (the daemon's long-poll, no busy polling); with
        ``timeout_s``, return the job as it is then."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left = _WAIT_CHUNK_S if deadline is None else min(_WAIT_CHUNK_S, deadline - time.monotonic())
            if left <= 0:
                return self.grasp_job(job_id)
            j = self._json(
                "GET",
                f"/api/v1/grasp-jobs/{job_id}",
                params={"wait_s": round(left, 3)},
                timeout_s=left + self._timeout_s,
            )
            job = GraspJob.from_json(j)
            if job.is_final:
                return job

    def cancel_grasp_job(self, job_id: int) -> GraspJob:
        return GraspJob.from_json(self._json("DELETE", f"/api/v1/grasp-jobs/{job_id}"))

    def verdict(self, job_id: int, held: bool) -> None:
        """An observer's verdict for the running attempt (``grasp_verdicts = "observer"``)."""
        self._json("POST", f"/api/v1/grasp-jobs/{job_id}/verdict", {"held": held})

    def grasp_job_recording(self, job_id: int, spring: Optional[str] = None) -> str:
        """The job's own rows of its run, as canonical CSV (proto/recording.md); with several
        springs name one (each spring has its own run and CSV)."""
        params = {} if spring is None else {"spring": spring}
        return self._request("GET", f"/api/v1/grasp-jobs/{job_id}/recording.csv", params=params).text

    def save_grasp_job_recording(
        self, job_id: int, path: Union[str, Path], spring: Optional[str] = None
    ) -> Path:
        p = Path(path)
        p.write_text(self.grasp_job_recording(job_id, spring), encoding="utf-8")
        return p

    # ---- identification experiments ---------------------------------------------

    def start_experiment(
        self, experiment: Union[str, "os.PathLike[str]", dict[str, Any]], spring: str = "default"
    ) -> dict[str, Any]:
        """Play an identification experiment on one spring, from the loop's next tick: the file
        ``smagrip excite`` writes (its path) or the same as a dict (``{"step": [{"setpoint_c":
        40, "duration_s": 120}, {"duty_pct": 60, "duration_s": 25}, ...]}``). Returns
        ``{"spring", "steps", "duration_s"}``. A bad step is a ``SmagripError`` naming it
        (``step[2].duty_pct``); a new setpoint, ``idle()`` or a fault ends the experiment."""
        if not isinstance(experiment, dict):
            experiment = _read_toml(Path(experiment))
        return self._json("PUT", f"/api/v1/springs/{quote(spring, safe='')}/experiment", experiment)

    def run_experiment(
        self,
        experiment: Union[str, "os.PathLike[str]", dict[str, Any]],
        spring: str = "default",
        timeout_s: Optional[float] = None,
    ) -> Run:
        """``start_experiment``, then block (on the telemetry stream) until the spring has played
        it to the end and return its run, ended (the spring's newest run: nothing else should
        start one on that spring meanwhile): ``run_recording(run.id)`` is the CSV that ``smagrip
        sysid --recording`` reads. ``SmagripError`` if the spring faults or a setpoint or idle
        from elsewhere ends the experiment early; ``TimeoutError`` after ``timeout_s`` wall
        seconds (default: the experiment's length at the daemon's speed, plus a minute)."""
        started = self.start_experiment(experiment, spring)
        # Every tick after the acceptance plays the experiment until its end (the loop takes
        # commands between ticks), so the first later sample without one is its end.
        since_t_s = self.status().engine_time_s or 0.0
        if timeout_s is None:
            timeout_s = started["duration_s"] / max(self.status().speed, 1e-9) + 60.0
        deadline = time.monotonic() + timeout_s
        start_t_s: Optional[float] = None  # engine time of the experiment's first tick
        with self.stream() as events:
            for event in events.iter(deadline=deadline):
                if event.get("type") != "sample" or event.get("spring", "default") != spring:
                    continue
                if event["t_s"] <= since_t_s:
                    continue
                if event.get("state") == "fault":
                    raise SmagripError(409, "fault", f"spring {spring} faulted during the experiment: {event.get('faults')}")
                progress = event.get("experiment")
                if progress is not None:
                    start_t_s = event["t_s"] - progress["elapsed_s"]
                    continue
                # Its end: played to the last step, or cut short (a setpoint, idle, from elsewhere).
                if start_t_s is not None and event["t_s"] - start_t_s < started["duration_s"] - 1e-6:
                    raise SmagripError(
                        409,
                        "conflict",
                        f"the experiment on spring {spring} was ended after {event['t_s'] - start_t_s:.1f} of "
                        f"{started['duration_s']:.1f} s (a setpoint or idle from elsewhere)",
                    )
                break
            else:
                raise TimeoutError(f"the experiment on spring {spring} did not end within {timeout_s:.0f} s")
        # Its run is the spring's newest (the spring is idle after it); the recorder closes it
        # just after the loop leaves it.
        while time.monotonic() < deadline:
            runs = self.runs(limit=1, spring=spring)
            if runs and runs[0].status != "active":
                return runs[0]
            time.sleep(0.05)
        raise TimeoutError(f"the run of the experiment on spring {spring} was not closed within {timeout_s:.0f} s")

    # ---- runs and telemetry -----------------------------------------------------

    def runs(
        self, limit: int = 100, before: Optional[int] = None, spring: Optional[str] = None
    ) -> list[Run]:
        params: dict[str, Any] = {"limit": limit}
        if before is not None:
            params["before"] = before
        if spring is not None:
            params["spring"] = spring
        return [Run.from_json(r) for r in self._json("GET", "/api/v1/runs", params=params)]

    def run_recording(self, run_id: int) -> str:
        return self._request("GET", f"/api/v1/runs/{run_id}/recording.csv").text

    def telemetry(self, seconds: float = 300.0, spring: Optional[str] = None) -> list[Sample]:
        """The recent history (at most the daemon's ``telemetry_history_s``): a sample per
        spring per tick, or the named spring's."""
        params: dict[str, Any] = {"seconds": seconds}
        if spring is not None:
            params["spring"] = spring
        return [Sample.from_json(s) for s in self._json("GET", "/api/v1/telemetry", params=params)]

    @contextmanager
    def stream(self) -> Iterator["Stream"]:
        """The telemetry WebSocket: one ``{"type": "sample", "spring": …}`` per spring per
        control tick, plus
        events (``setpoint_changed``, ``fault``, ``job``, ``store``, ``lagged``, …)."""
        parts = urlsplit(self.url)
        scheme = "wss" if parts.scheme == "https" else "ws"
        query = f"token={quote(self.token, safe='')}" if self.token else ""
        url = urlunsplit((scheme, parts.netloc, parts.path + "/api/v1/telemetry/ws", query, ""))
        with ws_connect(url, open_timeout=self._timeout_s, max_size=2**20) as ws:
            yield Stream(ws)


class Stream:
    """Messages of the telemetry WebSocket, decoded."""

    def __init__(self, ws: Any):
        self._ws = ws

    def iter(self, deadline: Optional[float] = None) -> Iterator[dict[str, Any]]:
        """Yield each message until ``deadline`` (a ``time.monotonic()`` value) passes."""
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return
            try:
                text = self._ws.recv(timeout=left)
            except TimeoutError:
                return
            yield json.loads(text)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return self.iter()


def _read_toml(path: Path) -> dict[str, Any]:
    """An experiment file (``tomllib``: Python 3.11+; older Pythons pass the dict instead)."""
    try:
        import tomllib
    except ModuleNotFoundError as e:  # pragma: no cover - Python < 3.11
        raise RuntimeError("reading a TOML experiment needs Python 3.11+ (tomllib); pass it as a dict") from e
    with open(path, "rb") as f:
        return tomllib.load(f)
