"""Service settings from the environment (pydantic-settings), one class per concern.

Each class has its own prefix, e.g. ``DATABASE_URL``, ``API_PORT``, ``PLANNING_CLEARANCE_M``,
``WORKER_CONTRACT_TIMEOUT_S``, ``MC_AIRCRAFT``. Nothing is read at import time: the composition root
(:mod:`app.bootstrap`) builds a :class:`Settings` once per process.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.api.auth import AuthSettings  # AUTH_*: bearer tokens (issue 5)
from app.api.limits import LimitSettings  # LIMITS_*: input limits (issue 5)
from app.services.uss import UssSettings  # USS_*: the F3548 USS-to-USS side (issue 5)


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


class PlanningSettings(BaseSettings):
    """Planner and occupancy parameters (metres, seconds)."""

    model_config = SettingsConfigDict(env_prefix="PLANNING_")

    clearance_m: float = Field(50.0, gt=0, description="NFZ clearance and vertiport margin")
    bin_s: float = Field(60.0, gt=0, description="t_d: occupancy time-bin length")
    window_s: float = Field(60.0, gt=0, description="t_d: OV window length")
    step_s: float = Field(30.0, gt=0, description="departure shift step inside the window")
    reservation_width_m: float = Field(120.0, gt=0, description="width of the provisional corridor")
    altitude_lower_m: float = Field(60.0, description="default altitude band, metres W84")
    altitude_upper_m: float = Field(120.0)
    max_replans: int = Field(3, ge=0, description="re-plans of one operation after contract conflicts")


class WorkerSettings(BaseSettings):
    """The contract worker (procrastinate) and its janitor."""

    model_config = SettingsConfigDict(env_prefix="WORKER_")

    queue: str = "contracts"
    bluesky_processes: int = Field(1, ge=1)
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
    seed: int | None = None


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
    )
