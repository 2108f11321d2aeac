"""The territory profile s(t) that the analyser hands to the adaptive controller."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True, slots=True)
class StaticProfile:
    """Static layer, computed once from the polygon geometry (paper: "Territory analyzer").

    All dimensionless, in [0, 1].
    """

    kappa: float  #: concavity index, eq. (1)
    rho_o: float  #: obstacle density, eq. (2)
    gamma: float  #: narrow-corridor factor (progressive erosion; docs/analyser.md)
    delta: float  #: point density |Ω| / |bbox(Ω)|
    Q: float  #: isoperimetric ratio 4π|Ω| / |∂Ω|²

    def to_json(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


@dataclass(frozen=True, slots=True)
class DynamicProfile:
    """Dynamic layer at time t."""

    phi: float  #: coverage progress, fraction of free cells scanned
    rho_r: float  #: redundancy ratio, fraction of scan events on already-scanned cells
    C_u: int  #: number of DBSCAN clusters of unscanned free cells
    beta: float  #: boundary pressure in [0, 1] (definition in docs/analyser.md)

    def to_json(self) -> dict[str, float]:
        d = asdict(self)
        return {k: (int(v) if k == "C_u" else float(v)) for k, v in d.items()}


@dataclass(frozen=True, slots=True)
class TerritoryProfile:
    """The merged profile s(t) = {κ, ρ_o, γ, δ, φ, ρ_r, C_u, β} (plus Q)."""

    static: StaticProfile
    dynamic: DynamicProfile

    # Flat accessors so the rules read like Table 3.
    @property
    def kappa(self) -> float:
        return self.static.kappa

    @property
    def rho_o(self) -> float:
        return self.static.rho_o

    @property
    def gamma(self) -> float:
        return self.static.gamma

    @property
    def delta(self) -> float:
        return self.static.delta

    @property
    def phi(self) -> float:
        return self.dynamic.phi

    @property
    def rho_r(self) -> float:
        return self.dynamic.rho_r

    @property
    def C_u(self) -> int:
        return self.dynamic.C_u

    @property
    def beta(self) -> float:
        return self.dynamic.beta

    def to_json(self) -> dict[str, float]:
        return {**self.static.to_json(), **self.dynamic.to_json()}
