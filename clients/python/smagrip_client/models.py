"""Typed views of the daemon's JSON (proto/openapi.json is the reference).

Each class keeps the full JSON it was built from in ``raw``, so a field added
by a newer daemon is never lost to a script.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

FINAL_JOB_STATES = frozenset({"succeeded", "failed", "cancelled", "interrupted"})


@dataclass(frozen=True)
class Spring:
    """One spring of the gripper (``GET /api/v1/springs``; ``default`` with one spring)."""

    name: str
    state: str  # idle, regulating, fault
    temp_c: Optional[float]
    setpoint_c: Optional[float]
    duty_pct: Optional[float]
    fan: Optional[bool]
    controller: Optional[str]
    plant: str
    channel: int
    faults: list[dict[str, Any]]
    # The identification experiment it plays: {"step", "steps", "elapsed_s", "duration_s"}.
    experiment: Optional[dict[str, Any]]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "Spring":
        return cls(
            name=j["name"],
            state=j["state"],
            temp_c=j.get("temp_c"),
            setpoint_c=j.get("setpoint_c"),
            duty_pct=j.get("duty_pct"),
            fan=j.get("fan"),
            controller=j.get("controller"),
            plant=j["plant"],
            channel=j.get("channel", 0),
            faults=list(j.get("faults") or []),
            experiment=j.get("experiment"),
            raw=j,
        )


@dataclass(frozen=True)
class Status:
    """``GET /api/v1/status``: the gripper. With several springs the top-level fields summarise
    them (mean temperature, the shared setpoint or ``None``); ``springs`` has each."""

    state: str  # idle, regulating, grasping, fault
    temp_c: Optional[float]
    setpoint_c: Optional[float]
    duty_pct: Optional[float]
    fan: Optional[bool]
    controller: Optional[str]
    inference_backend: Optional[str]
    backend: str
    plant: str
    faults: list[dict[str, Any]]
    engine_time_s: Optional[float]
    speed: float
    grasp_job: Optional[int]
    springs: list[Spring]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "Status":
        return cls(
            state=j["state"],
            temp_c=j.get("temp_c"),
            setpoint_c=j.get("setpoint_c"),
            duty_pct=j.get("duty_pct"),
            fan=j.get("fan"),
            controller=j.get("controller"),
            inference_backend=j.get("inference_backend"),
            backend=j["backend"],
            plant=j["plant"],
            faults=list(j.get("faults") or []),
            engine_time_s=j.get("engine_time_s"),
            speed=j["speed"],
            grasp_job=j.get("grasp_job"),
            springs=[Spring.from_json(s) for s in j.get("springs") or []],
            raw=j,
        )


@dataclass(frozen=True)
class Attempt:
    """One temperature of a grasp job. Times: ``*_at`` wall (RFC 3339), ``*_t_s`` engine seconds."""

    temp_c: float
    verdict: Optional[str]  # held, slipped, crushed; None while running or after a timeout
    mean_temp_c: Optional[float]
    started_at: Optional[str]
    started_t_s: Optional[float]
    ended_at: Optional[str]
    ended_t_s: Optional[float]

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "Attempt":
        return cls(
            temp_c=j["temp_c"],
            verdict=j.get("verdict"),
            mean_temp_c=j.get("mean_temp_c"),
            started_at=j.get("started_at"),
            started_t_s=j.get("started_t_s"),
            ended_at=j.get("ended_at"),
            ended_t_s=j.get("ended_t_s"),
        )


@dataclass(frozen=True)
class GraspJob:
    """A grasp job (``GET /api/v1/grasp-jobs/{id}``)."""

    id: int
    state: str  # queued, running, succeeded, failed, cancelled, interrupted
    object_name: str
    after_job: str
    attempts: list[Attempt]
    final_temp_c: Optional[float]
    awaiting_verdict: bool
    error: Optional[str]
    run_id: Optional[int]
    run_t0_s: Optional[float]
    # Each spring's run: {"spring", "run_id", "run_t0_s"} (run_id/run_t0_s are the first's).
    runs: list[dict[str, Any]]
    started_t_s: Optional[float]
    finished_t_s: Optional[float]
    raw: dict[str, Any] = field(repr=False)

    @property
    def is_final(self) -> bool:
        return self.state in FINAL_JOB_STATES

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "GraspJob":
        return cls(
            id=j["id"],
            state=j["state"],
            object_name=j["object"]["name"],
            after_job=j.get("after_job", "hold"),
            attempts=[Attempt.from_json(a) for a in j.get("attempts", [])],
            final_temp_c=j.get("final_temp_c"),
            awaiting_verdict=bool(j.get("awaiting_verdict")),
            error=j.get("error"),
            run_id=j.get("run_id"),
            run_t0_s=j.get("run_t0_s"),
            runs=list(j.get("runs") or []),
            started_t_s=j.get("started_t_s"),
            finished_t_s=j.get("finished_t_s"),
            raw=j,
        )


@dataclass(frozen=True)
class Run:
    """A recorded regulation session (``GET /api/v1/runs``)."""

    id: int
    started_at: str
    ended_at: Optional[str]
    status: str
    controller: str
    samples: int
    spring: str
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "Run":
        return cls(
            id=j["id"],
            started_at=j["started_at"],
            ended_at=j.get("ended_at"),
            status=j["status"],
            controller=j["controller"],
            samples=j["samples"],
            spring=j.get("spring", "default"),
            raw=j,
        )


@dataclass(frozen=True)
class Sample:
    """One control tick from the telemetry stream or history. ``t_s`` is engine time."""

    t_s: float
    setpoint_c: Optional[float]
    temp_c: Optional[float]  # None on a sensor fault
    action: int
    duty_pct: float
    fan: bool
    controller: str
    state: str
    spring: str
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, j: dict[str, Any]) -> "Sample":
        return cls(
            t_s=j["t_s"],
            setpoint_c=j.get("setpoint_c"),
            temp_c=j.get("temp_c"),
            action=j["action"],
            duty_pct=j["duty_pct"],
            fan=j["fan"],
            controller=j["controller"],
            state=j["state"],
            spring=j.get("spring", "default"),
            raw=j,
        )
