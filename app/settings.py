"""Service settings from the environment (pydantic-settings), one class per concern.

Each class has its own prefix, e.g. ``DATABASE_URL``, ``API_PORT``, ``PLANNING_CLEARANCE_M``,
``WORKER_CONTRACT_TIMEOUT_S``, ``MC_AIRCRAFT``. Nothing is read at import time: the composition root
(:mod:`app.bootstrap`) builds a :class:`Settings` once per process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

F3548_MAX_VERTICES = 10_000  # ASTM F3548-21 OiMaxVertices
F3548_PLAN_HORIZON_DAYS = 30  # ASTM F3548-21 OiMaxPlanHorizonDays
MAX_INTENT_VOLUMES = 2000  # most Volume4Ds one operational intent may carry (the wire models' cap)


class DatabaseSettings(BaseSettings):
    """PostgreSQL + PostGIS. ``DATABASE_URL`` is a plain ``postgresql://`` URL (libpq form)."""

    model_config = SettingsConfigDict(env_prefix="DATABASE_")

    url: str = "postgresql://postgres@127.0.0.1:5432/uam"
    pool_size: int = Field(10, ge=1, le=100)
    connect_timeout_s: float = Field(5.0, gt=0)

    @field_validator("url")
    @classmethod
    def _plain_postgres(cls, value: str) -> str:
        if not value.startswith(("postgresql://", "postgres://")):
            raise ValueError("DATABASE_URL must be a plain postgresql:// URL")
        return value

    @property
    def sqlalchemy_url(self) -> str:
        """The same URL for SQLAlchemy with the psycopg 3 driver."""
        rest = self.url.split("://", 1)[1]
        return f"postgresql+psycopg://{rest}"


class ApiSettings(BaseSettings):
    """The HTTP API (uvicorn)."""

    model_config = SettingsConfigDict(env_prefix="API_")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    max_wait_s: float = Field(600.0, gt=0, description="upper bound of ?timeout for ?wait=true")
    default_wait_s: float = Field(120.0, gt=0)
    worker_alive_s: float = Field(60.0, gt=0, description="a worker heartbeat younger than this is alive")
    planning_threads: int = Field(
        2,
        ge=1,
        le=32,
        description="threads that plan new intents at once (POST /operations); more requests wait without a"
        " thread, so reads are never queued behind plans",
    )
    planning_queue_s: float = Field(
        30.0,
        gt=0,
        le=600,
        description="a POST /operations that waits longer than this for a planning thread is answered 503"
        " with Retry-After (an overloaded API sheds load instead of planning for clients that gave up)",
    )


class PlanningSettings(BaseSettings):
    """Planner and occupancy parameters (metres, seconds)."""

    model_config = SettingsConfigDict(env_prefix="PLANNING_")

    clearance_m: float = Field(50.0, gt=0, description="NFZ clearance and vertiport margin")
    bin_s: float = Field(60.0, gt=0, description="t_d: occupancy time-bin length")
    window_s: float = Field(10.0, gt=0, description="OV window length (the provisional corridor's too)")
    window_margin_s: float = Field(
        2.0, ge=0, le=60, description="OV and corridor time ranges widened by this on both sides"
    )
    footprint_margin_m: float = Field(
        3.0, ge=0, le=100, description="OV footprints buffered by this (navigation error the fleet lacks)"
    )
    arrival_tail_s: float = Field(
        5.0, ge=0, description="the corridor runs on this long after the latest arrival"
    )
    step_s: float = Field(30.0, gt=0, description="departure shift step inside the window")
    quick_weight: float = Field(
        1.5,
        ge=1,
        le=5,
        description="weighted A* of the scheduler's quick pass under traffic (routes at most this factor"
        " longer than the slot's shortest; 1: exact); static searches stay exact",
    )
    full_weight: float = Field(
        1.0,
        ge=1,
        le=5,
        description="the same for the scheduler's second pass (detours up to 2x); 1 (default): exact, so"
        " a slot the quick pass missed gets the exact search",
    )
    search_tries: int = Field(
        3,
        ge=0,
        le=10,
        description="re-plan searches without the airspace lock (each met by a commit) before one under it",
    )
    submit_search_tries: int = Field(
        1,
        ge=0,
        le=10,
        description="searches of a new intent without the airspace lock (each met by a commit is tried"
        " again) before one under it; 0: under the lock",
    )
    reservation_width_m: float = Field(
        54.0, gt=0, description="half-width of the provisional corridor, and the planner's separation"
    )
    speed_uncertainty_mps: float = Field(1.0, ge=0, description="the ETA band's speed uncertainty")
    along_track_tolerance_m: float = Field(
        30.0, ge=0, description="schedule keeping: the ETA band's drift bound along track"
    )
    altitude_lower_m: float = Field(60.0, description="default altitude band, metres W84")
    altitude_upper_m: float = Field(120.0)
    altitude_layers: int = Field(
        1,
        ge=1,
        le=12,
        description="altitude layers by course: an intent without its own band flies in one of this many"
        " equal layers of the default band, chosen by its course (360/L-degree sectors from north); 1: the"
        " whole band for every flight",
    )
    vicinity_m: float = Field(
        1000.0,
        ge=0,
        description="with altitude layers: within this distance (metres) of its origin or destination a"
        " flight may use the default band's bottom up to its layer's top (climb and descent)",
    )
    max_replans: int = Field(3, ge=0, description="re-plans of one operation after contract conflicts")
    pads: bool = Field(
        True, description="schedule vertiport pads (take-off and landing slots); false: airspace alone"
    )
    pad_movement_s: float = Field(
        90.0, gt=0, le=3600, description="seconds one take-off or landing holds a pad (a vertiport's default)"
    )


class WorkerSettings(BaseSettings):
    """The contract worker (procrastinate) and its janitor."""

    model_config = SettingsConfigDict(env_prefix="WORKER_")

    queue: str = "contracts"
    bluesky_processes: int = Field(1, ge=1)
    nice: int = Field(
        10,
        ge=0,
        le=19,
        description="the worker and its BlueSky processes run at this nice level (0: unchanged), so that on"
        " a shared machine the API's answers get the CPU first and the contracts use what is left",
    )
    lock_nice: int = Field(
        0,
        ge=-20,
        le=19,
        description="a worker thread runs at this nice level while it holds the airspace lock (its commit),"
        " not at WORKER_NICE: else the API waits for the lock while the holder waits for the CPU behind"
        " the worker's simulations (needs root or CAP_SYS_NICE; without it the thread keeps its level)",
    )
    batch_size: int = Field(
        32,
        ge=1,
        le=64,
        description="most contracts flown in one BlueSky run; the worker runs twice as many jobs at once"
        " (1: one job at a time, each flown alone). A run's BlueSky CPU per metro contract: ~0.5 s"
        " at 8, ~0.3 s at 32 (benchmarks/results/batch_contracts.txt)",
    )
    batch_window_s: float = Field(
        0.2,
        ge=0,
        le=5,
        description="a BlueSky run waits for more contracts until none came for this long (at most 10x)",
    )
    heartbeat_s: float = Field(5.0, gt=0)
    stalled_after_s: float = Field(20.0, gt=0, description="a worker silent this long is dead")
    janitor_interval_s: float = Field(5.0, gt=0)
    contract_timeout_s: float = Field(
        900.0, gt=0, description="a planned operation older than this is rejected"
    )
    max_attempts: int = Field(3, ge=1, description="job attempts (stalled-job retries) before rejection")
    shutdown_timeout_s: float = Field(10.0, gt=0, description="graceful stop: wait this long for the job")


class MonteCarloDefaults(BaseSettings):
    """Default Monte-Carlo settings of a contract (overridable per intent)."""

    model_config = SettingsConfigDict(env_prefix="MC_")

    aircraft: int = Field(100, ge=2, le=1000)
    aircraft_type: str = "AMZN"
    initial_radius_m: float = Field(30.0, ge=0)
    speed_mode: str = Field(
        "cruise", pattern="^(cruise|paper)$", description="cruise: the intent's speed +- the spread"
    )
    speed_spread_mps: float = Field(1.0, ge=0, description="speed spread of the fleet (cruise mode)")
    chunk_s: float = Field(
        20.0, gt=0, description="t_d: re-injection interval, short enough to keep the schedule tolerance"
    )
    turn_radius_m: float = Field(
        45.0, gt=0, description="the fleet turns no wider than this: it follows the route's corner arcs"
    )
    seed: int | None = None


def _default_dev_key_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uam-deconfliction"


class AuthSettings(BaseSettings):
    """Bearer-token verification (``AUTH_*``)."""

    model_config = SettingsConfigDict(env_prefix="AUTH_")

    mode: Literal["jwt", "dev", "none"] = Field(
        "jwt", description="'jwt' (production), 'dev' (local dev key) or 'none' (no authentication)"
    )
    public_key_file: Path | None = Field(None, description="PEM RSA public key that signs tokens")
    jwks_file: Path | None = Field(None, description="JWKS file with the token-signing keys")
    audience: str = Field("uam-deconfliction", description="required 'aud' claim")
    issuer: str | None = Field(None, description="required 'iss' claim, when set")
    leeway_s: float = Field(30.0, ge=0, le=300, description="clock skew allowed on exp/nbf/iat, seconds")
    dev_key_dir: Path = Field(default_factory=_default_dev_key_dir, description="dev mode key pair folder")
    dev_token_ttl_s: int = Field(12 * 3600, gt=0, description="lifetime of minted dev tokens, seconds")


class LimitSettings(BaseSettings):
    """Input limits (``LIMITS_*``)."""

    model_config = SettingsConfigDict(env_prefix="LIMITS_")

    max_vertices: int = Field(F3548_MAX_VERTICES, ge=3, le=F3548_MAX_VERTICES)
    max_plan_horizon_days: float = Field(F3548_PLAN_HORIZON_DAYS, gt=0, le=F3548_PLAN_HORIZON_DAYS)
    max_area_km2: float = Field(2500.0, gt=0, description="largest polygon or query area, km^2")
    max_body_bytes: int = Field(4 * 1024 * 1024, ge=1024, description="largest request body, bytes")
    max_volumes: int = Field(
        MAX_INTENT_VOLUMES, ge=1, le=MAX_INTENT_VOLUMES, description="most Volume4Ds in one intent"
    )


class UssSettings(BaseSettings):
    """This USS on the F3548 side (``USS_*``)."""

    model_config = SettingsConfigDict(env_prefix="USS_")

    base_url: str = Field("http://127.0.0.1:8000", description="our public base URL (no trailing '/')")
    manager: str = Field("uam-deconfliction", min_length=1, description="our USS identity in references")
    allow_same_priority_conflicts: bool = Field(False, description="F3548: the regulator's choice")
    peer_token_file: str | None = Field(None, description="file with our bearer token for calling peers")
    peer_audience: str | None = Field(None, description="'aud' of dev tokens minted for peers")
    notify_timeout_s: float = Field(5.0, gt=0)
    notify_max_attempts: int = Field(12, ge=1)
    notify_base_delay_s: float = Field(0.5, gt=0)
    notify_max_delay_s: float = Field(120.0, gt=0)
    outbox_interval_s: float = Field(0.5, gt=0, description="idle poll interval of the outbox loop")


class ConformanceSettings(BaseSettings):
    """Flight conformance: activation window, telemetry limits, the monitor (``CONFORMANCE_*``)."""

    model_config = SettingsConfigDict(env_prefix="CONFORMANCE_")

    activate_before_s: float = Field(600.0, ge=0, description="activation opens this long before departure")
    activate_after_s: float = Field(300.0, ge=0, description="... and closes this long after it")
    max_gap_s: float = Field(10.0, gt=0, description="an Activated flight silent this long is Nonconforming")
    departure_grace_s: float = Field(
        10.0, ge=0, description="in the take-off disc this long after the departure: then not departed"
    )
    contingent_after_s: float = Field(60.0, gt=0, description="continuous non-conformance -> Contingent")
    lateral_slack_m: float = Field(5.0, ge=0, description="least horizontal slack (or the report's accuracy)")
    vertical_slack_m: float = Field(5.0, ge=0, description="least vertical slack (or the report's accuracy)")
    off_nominal_horizon_s: float = Field(60.0, gt=0, description="off-nominal volume: H in r = v H + a + m")
    off_nominal_margin_m: float = Field(20.0, ge=0, description="off-nominal volume: the margin m")
    off_nominal_vertical_margin_m: float = Field(
        10.0, ge=0, description="off-nominal band: alt +- (a_v + this)"
    )
    max_batch: int = Field(1000, ge=1, le=100_000, description="most reports in one telemetry batch")
    max_future_s: float = Field(5.0, ge=0, description="a report more than this ahead of now is refused")
    end_grace_s: float = Field(600.0, ge=0, description="reports accepted this long after the contract ends")
    events_recheck_s: float = Field(
        5.0, gt=0, description="GET /events also re-reads the table this often (NOTIFY wakes it at once)"
    )
    end_silent_after_s: float = Field(
        120.0, gt=0, description="a flight past its contract's end and silent this long is Ended"
    )


class OperationsSettings(BaseSettings):
    """How operations end on their own (the janitor)."""

    model_config = SettingsConfigDict(env_prefix="OPERATIONS_")

    expire_after_s: float = Field(
        300.0, ge=0, description="a Planned or Accepted operation is Ended this long after its last volume"
    )
    expire_batch: int = Field(500, ge=1, description="most operations one janitor round ends")


class RetentionSettings(BaseSettings):
    """Time-partitioned storage (volumes, telemetry, operator events, the outbox) and its retention."""

    model_config = SettingsConfigDict(env_prefix="RETENTION_")

    days: float = Field(7.0, gt=0, description="rows of ended operations are kept this long, days")
    partition_s: int = Field(86400, ge=3600, description="partition length, seconds (divides a day)")
    ahead_days: float = Field(2.0, gt=0, description="partitions made this far ahead (volumes: plan horizon)")
    interval_s: float = Field(3600.0, gt=0, description="the janitor maintains the partitions this often")
    lock_timeout_s: float = Field(2.0, gt=0, description="a partition DDL waits this long for its lock")

    @field_validator("partition_s")
    @classmethod
    def _divides_a_day(cls, value: int) -> int:
        if 86400 % value != 0:
            raise ValueError("RETENTION_PARTITION_S must divide a day (86400 s)")
        return value


class ObservabilitySettings(BaseSettings):
    """Metrics (Prometheus) and logs (``METRICS_*``, ``LOG_*`` are read by their own names)."""

    model_config = SettingsConfigDict(env_prefix="")

    metrics_enabled: bool = Field(
        True, description="METRICS_ENABLED: GET /metrics on the API's port, workers on WORKER_METRICS_PORT"
    )
    worker_metrics_port: int = Field(
        9101, ge=0, le=65535, description="WORKER_METRICS_PORT: a worker's metrics port (0: any free port)"
    )
    worker_metrics_host: str = Field("127.0.0.1", description="WORKER_METRICS_HOST: its bind address")
    metrics_sd_dir: Path | None = Field(
        None, description="METRICS_SD_DIR: each worker writes its target here (Prometheus file_sd)"
    )
    log_format: Literal["json", "text"] = Field("json", description="LOG_FORMAT: json lines, or text")
    log_level: str = Field("INFO", description="LOG_LEVEL")


@dataclass(frozen=True)
class Settings:
    """All settings of one process."""

    database: DatabaseSettings = field(default_factory=DatabaseSettings)
    api: ApiSettings = field(default_factory=ApiSettings)
    planning: PlanningSettings = field(default_factory=PlanningSettings)
    worker: WorkerSettings = field(default_factory=WorkerSettings)
    monte_carlo: MonteCarloDefaults = field(default_factory=MonteCarloDefaults)
    auth: AuthSettings = field(default_factory=AuthSettings)
    limits: LimitSettings = field(default_factory=LimitSettings)
    uss: UssSettings = field(default_factory=UssSettings)
    conformance: ConformanceSettings = field(default_factory=ConformanceSettings)
    observability: ObservabilitySettings = field(default_factory=ObservabilitySettings)
    operations: OperationsSettings = field(default_factory=OperationsSettings)
    retention: RetentionSettings = field(default_factory=RetentionSettings)


def load_settings() -> Settings:
    """Read every settings class from the environment now."""
    return Settings(
        database=DatabaseSettings(),
        api=ApiSettings(),
        planning=PlanningSettings(),
        worker=WorkerSettings(),
        monte_carlo=MonteCarloDefaults(),
        auth=AuthSettings(),
        limits=LimitSettings(),
        uss=UssSettings(),
        conformance=ConformanceSettings(),
        observability=ObservabilitySettings(),
        operations=OperationsSettings(),
        retention=RetentionSettings(),
    )
