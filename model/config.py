"""The one configuration object of tauflow.

Every parameter of the algorithm (Shi, Dong, Pundlik, Luo, Sensors 19(4):807, 2019,
Section 3) and every quantity derived from it lives here.  The float model, the
evaluation, the fixed-point model and the RTL all read it; nothing else writes a
parameter down.

Choices where the paper is ambiguous (each measured by ``tauflow ablate``):

``sigma_s``
    The paper prints "standard deviation sigma_S = NS" for the spatial Gaussian of
    Eq. (2).  Read literally (sigma = 41 over 41 taps) the window is almost flat
    (``sigma_s=None`` means ``ns``: the paper preset and the small configuration).  The
    default is ``ns / 3``, better on every Table 1 pattern of the validation views and
    worse on their TTC (``tauflow ablate``; README, Choices).
``latency_frames``
    Eq. (5) subtracts NT/2 frames.  A symmetric FIR of odd length NT delays by
    (NT - 1)/2 frames exactly; ``None`` means the paper's NT/2.
``border``
    The filters need ``dog_size // 2 + ns // 2`` pixels of context on every side; flow
    closer to the frame edge than that sees zero padding, so it is marked invalid (the
    paper's Figure 6 leaves the border uncoloured too).  With that margin the padding
    rule cannot change any valid output.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["Config", "Fmt", "Formats", "DEFAULT", "PAPER", "PRESETS", "small_config", "check_noise"]

#: Frequency at which a Gaussian's frequency response falls to one half, times sigma.
_HALF_POWER = math.sqrt(math.log(2.0) / (2.0 * math.pi**2))


def gauss_taps(n: int, sigma: float) -> np.ndarray:
    """Normalised (sum 1) Gaussian window of ``n`` taps centred on tap ``n // 2``.

    ``sigma = inf`` gives the flat window.
    """
    k = np.arange(n) - n // 2
    w = np.ones(n) if math.isinf(sigma) else np.exp(-(k**2) / (2.0 * sigma**2))
    return w / w.sum()


def gabor_taps(n: int, f: float, sigma: float | None = None) -> np.ndarray:
    """Complex Gabor of Eq. (3): Gauss(z) exp(i 2 pi f z), sigma_Z = 1/f by default."""
    if sigma is None:
        sigma = math.inf if f == 0 else 1.0 / abs(f)
    k = np.arange(n) - n // 2
    return gauss_taps(n, sigma) * np.exp(2j * math.pi * f * k)


@dataclass(frozen=True)
class Fmt:
    """A two's-complement (or unsigned) fixed-point format: ``width`` bits, ``frac`` of
    them fractional.  The value of code ``c`` is ``c * 2**-frac``."""

    width: int
    frac: int
    signed: bool = True

    def __post_init__(self):
        if self.width < 1 or (self.signed and self.width < 2):
            raise ValueError(f"format too narrow: {self}")

    @property
    def min(self) -> int:
        return -(1 << (self.width - 1)) if self.signed else 0

    @property
    def max(self) -> int:
        return (1 << (self.width - 1)) - 1 if self.signed else (1 << self.width) - 1

    @property
    def lsb(self) -> float:
        return 2.0**-self.frac

    def __str__(self) -> str:
        ints = self.width - self.frac - (1 if self.signed else 0)
        return f"{'s' if self.signed else 'u'}Q{ints}.{self.frac}"


@dataclass(frozen=True)
class Formats:
    """Every fixed-point format of the bit-accurate model and of the RTL.

    Values are in pixel units (an 8-bit pixel is 0..255), energies in pixel^2, flow in
    pixels/frame, divergence in 1/frame.  Each stage rounds half up
    (``(acc + 2**(s-1)) >> s``) into its output format and saturates to it; the
    accumulators in between are exact (their widths follow from these and are checked
    by the interval analysis in ``tauflow.model.fixed``).  Formats whose width follows
    from others (energy, sums) are derived there, not written here.
    """

    pixel: Fmt = Fmt(8, 0, False)
    #: Taps of the two DoG Gaussians (18 bits: a DSP48E1 B port).
    dog_coef: Fmt = Fmt(18, 16)
    #: Vertical Gaussian of the DoG, before the horizontal one (unsigned: a mean of pixels).
    dog_mid: Fmt = Fmt(16, 8, False)
    #: DoG output = the frame-history word.
    dog: Fmt = Fmt(12, 4)
    temporal_coef: Fmt = Fmt(18, 17)
    #: Real and imaginary parts of each temporal Gabor output; the word of the
    #: horizontal channel's spatial line memory.  sQ7.4, 12 bits (was sQ7.8, 16).
    temporal: Fmt = Fmt(12, 4)
    spatial_coef: Fmt = Fmt(18, 17)
    #: Gauss(y) (horizontal channel) or Gauss(x) (vertical channel) of the temporal
    #: outputs; the word of the vertical channel's spatial line memory.  sQ7.5, 13 bits
    #: (was sQ7.10, 18).  With ``temporal`` the narrowest pair that passes both the width
    #: sweep's 2% test (MAE -0.1%, TTC RMS -2.5% against the float model, each alone)
    #: and the per-pixel test against the float flow (``tests/test_fixed.py``; at 12
    #: bits here the mean difference from the float flow doubles on some images); the
    #: two line memories are 29% smaller.
    spatial_mid: Fmt = Fmt(13, 5)
    #: Where the spatial Gauss of each channel rounds: False (the default and fast
    #: builds' order), DoG -> temporal Gabor (``temporal``) -> Gauss (``spatial_mid``) ->
    #: Gabor; True, the Gauss first, on the DoG frame: DoG -> Gauss (``gauss_dog``, each
    #: channel its own: along y for the horizontal channel, along x for the vertical)
    #: -> that channel's temporal Gabor (rounded to ``spatial_mid``) -> Gabor.  The
    #: filters are linear and commute exactly (zero padding included), so the float
    #: model is the same either way; only the fixed-point roundings move.  Gauss first,
    #: the horizontal channel's line memory holds DoG-rate words (``ns`` lines of one
    #: ``gauss_dog`` word a column) instead of ``ns`` lines of every temporal output,
    #: and on a probe grid (``Config.stride`` s) each channel's Gauss and temporal
    #: filter run on every s-th line across it only: the order a build for wide frames
    #: needs (``tauflow fixed ops``).  Not in the RTL yet (``Pipeline`` refuses it).
    gauss_first: bool = False
    #: Gauss of the DoG, Gauss-first order only (``gauss_first``): sQ7.4, 12 bits, the
    #: DoG word's format (a unit-sum positive window cannot leave the DoG's range), so a
    #: history of these words costs what the DoG history does; wider words measured no
    #: closer to the float flow on validation sequences (README, "Gauss first").
    gauss_dog: Fmt = Fmt(12, 4)
    #: Real and imaginary parts of each complex spatial Gabor output.
    spatial: Fmt = Fmt(18, 10)
    #: Fractional bits of log2 in the normalised and opponent features, and the
    #: mantissa bits the leading-one detector's table looks up (6 and 6: the width
    #: sweep's narrowest tested setting, no measurable loss against 12 and 10).
    log_frac: int = 6
    log_mantissa: int = 6
    #: Right shift from an energy to the raw-feature word (``feature == "raw"``).
    raw_shift: int = 13
    #: Width of the forest's feature word, also the node threshold; its fractional bits
    #: are ``log_frac`` (:attr:`feature`).  13: a log2 feature difference lies within
    #: +-(energy total width << log_frac) codes (``tauflow fixed bounds``), so it never
    #: saturates.  The raw-energy feature (``feature="raw"``) saturates there; the
    #: paper's 24 bits (:data:`PAPER`) hold more of its range.
    feature_bits: int = 13
    #: Leaf value, pixels/frame: sQ6.5, 12 bits (the paper's leaf is 12), in the low
    #: bits of the node's threshold field (so no wider node word).  A boosted forest's
    #: leaf is ``n_trees`` times its tree's value plus the initial prediction (+-32 in
    #: the shipped forest), so the leaves need the range the average does
    #: not.  The flow, the average: sQ4.5, 10 bits (the width sweep found 10 within its
    #: 2% test: MAE -0.1%, TTC RMS -2.7% vs float).
    leaf: Fmt = Fmt(12, 5)
    flow: Fmt = Fmt(10, 5)
    #: Node memory fields: feature index and child address widths.  The paper's
    #: addresses are 12 bits; 10 reach the 1,024 words that 500 splits (1,001 nodes)
    #: need, and make the word 52 bits: one 36-bit and one 18-bit block RAM wide
    #: (56 bits take two 36-bit ones).  ``Config`` checks that ``max_splits`` fits.
    node_feature_bits: int = 8
    node_addr_bits: int = 10
    #: Largest relative error allowed of the shift-add constant that divides the sum
    #: of the tree outputs by the number of trees (more terms until met).
    avg_max_error: float = 2.0**-9
    #: Reciprocal table of the smoothing window's valid count: fractional bits (27: the
    #: largest entry, 1/1261, fits 18 signed bits, one DSP48E1 B port).
    recip_frac: int = 27
    #: Smoothed divergence, 1/frame: what the TTC table compares.
    div: Fmt = Fmt(24, 18)
    ttc_code_bits: int = 6

    @property
    def temporal_word(self) -> Fmt:
        """The temporal filter's output word: ``temporal``, or Gauss first
        (:attr:`gauss_first`) ``spatial_mid`` (the temporal output is then the Gauss
        pass's)."""
        return self.spatial_mid if self.gauss_first else self.temporal

    @property
    def feature(self) -> Fmt:
        """The feature word: ``feature_bits`` wide, ``log_frac`` fractional bits (the
        raw-energy feature, ``E >> raw_shift``, uses the same word as an integer)."""
        return Fmt(self.feature_bits, self.log_frac)

    def replace(self, **changes) -> "Formats":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, d: dict) -> "Formats":
        kw = {}
        for f in dataclasses.fields(cls):
            if f.name in d:
                v = d[f.name]
                kw[f.name] = Fmt(**v) if isinstance(v, dict) else v
        return cls(**kw)


def check_noise(sigma: float = 0.0, flicker: float = 0.0) -> None:
    """The rule of a camera's noise and flicker settings
    (:func:`~tauflow.model.sequences.sensor_noise`, ``Config.train_noise`` and
    ``train_flicker``): a finite sigma >= 0 grey levels, a
    flicker fraction in [0, 1).  Raises ValueError."""
    if not 0 <= sigma < float("inf"):
        raise ValueError(f"noise sigma must be a number of grey levels >= 0, got {sigma}")
    if not 0 <= flicker < 1:
        raise ValueError(f"flicker must be a fraction in [0, 1), got {flicker}")


@dataclass(frozen=True)
class Config:
    """Parameters of the TTC pipeline (defaults: the paper's Section 3).

    Frequencies are in cycles/pixel (spatial) and cycles/frame (temporal); speeds in
    pixels/frame; times in seconds unless a name says ``frames``.
    """

    # --- motion energy -------------------------------------------------------------
    dog_size: int = 41
    dog_band: tuple[float, float] = (0.025, 0.25)
    nt: int = 15
    ft_step: float = 0.05
    ft_count: int = 8  # non-negative frequencies besides 0: fT in {0, +-step, ..., +-count*step}
    ns: int = 41
    fs: tuple[float, ...] = (0.025, 0.05, 0.075, 0.1)
    sigma_s: float | None = None
    energy_threshold: float = 1e-5
    #: "raw": the paper's energies; "normalized": log2(E / sum E) per channel (default:
    #: better on every pattern of the Table 1 protocol, see README).
    feature: str = "normalized"
    #: Append opponent features log2 E(fS, +fT) - log2 E(fS, -fT), fT > 0.
    opponent: bool = True
    #: Feed the orthogonal channel's features to the trees too (2 x n_features inputs).
    cross_channel: bool = False
    # --- the forest (its trees are walked and averaged the same way either kind) -----
    #: "boosted": gradient-boosted trees (squared error, ``learning_rate``, each tree fit
    #: to the residual of the ones before; scikit-learn's histogram boosting), stored so
    #: that the engine's average of the leaves is the boosted sum: leaf = n_trees *
    #: (tree value) + the initial prediction.  "random": the paper's random forest
    #: (bootstrap samples, ``max_features`` per split, leaves averaged).  Boosting
    #: undoes much of the random forest's shrinkage toward zero and is better on every
    #: Table 1 pattern of the validation images (``tauflow ablate``).
    forest_kind: str = "boosted"
    learning_rate: float = 0.2
    n_trees: int = 20
    max_splits: int = 500
    max_depth: int = 11
    min_samples_leaf: int = 50
    #: Fraction of the features tried at each split.
    max_features: float = 1.0
    train_samples: int = 400_000
    train_locations: int = 10
    train_speed: float = 8.5
    #: "square": (vx, vy) uniform in [-train_speed, train_speed]^2 (the paper);
    #: "polar": direction uniform, speed uniform in [0, train_speed].
    train_speeds: str = "polar"
    #: Fraction of training sequences whose motion is locally affine (translation plus
    #: expansion and rotation, each rate uniform in +-train_affine_rate per frame) rather
    #: than a pure translation; the label is the flow at the sample pixel.  Off by
    #: default: measured slightly worse (``tauflow ablate``).
    train_affine: float = 0.0
    train_affine_rate: float = 0.05
    #: Camera effects on the training frames (:func:`~tauflow.model.sequences.sensor_noise`,
    #: as ``tauflow eval ttc --noise`` applies them): each training sample's frames get
    #: Gaussian noise of a sigma drawn uniform in ``[0, train_noise]`` grey levels and
    #: each frame a brightness factor uniform in ``1 +- train_flicker``.  0: clean frames
    #: (the training set is then the one without these fields; the paper's and the small
    #: configuration's), see :data:`DEFAULT`.
    train_noise: float = 0.0
    train_flicker: float = 0.0
    train_images: int = 30
    image_size: tuple[int, int] = (240, 320)  # (height, width) of the paper's frames
    # --- weighted voting baseline (Eq. 6) -----------------------------------------------
    vote_range: float = 8.0
    vote_step: float = 0.1
    vote_eps: float = 0.01
    # --- divergence, smoothing, TTC ------------------------------------------------
    #: The probe grid: flow, divergence, smoothing and TTC at every ``stride``-th pixel
    #: of every ``stride``-th row (rows and columns 0, s, 2s, ...; the paper's
    #: predecessor, Shi & Luo 2018, probed 160x120 points of 320x240), while the filters
    #: see every camera pixel.  A power of two (the divergence's 1/(2s) is a shift).
    #: The flow at a grid pixel does not depend on it.
    stride: int = 1
    #: Smoothing window side in grid points; None: NS at stride 1, else the odd number
    #: nearest NS / stride (the same neighbourhood in camera pixels).
    smooth_size: int | None = None
    invalid_fraction: float = 0.25
    latency_frames: float | None = None
    fps: float = 30.0
    ttc_min: float = 0.5
    ttc_max: float = 5.0
    ttc_step: float = 0.1
    #: Map the divergence through the forest's fitted calibration before Eq. (5)
    #: (``tauflow calibrate``; see :mod:`tauflow.model.calibrate`).  False: the paper's
    #: table exactly.
    ttc_calibrated: bool = True
    border: bool = True
    #: Fixed-point formats (the bit-accurate model and the RTL; no effect on the float
    #: model, hence not part of equality).
    fx: Formats = field(default_factory=Formats, compare=False)
    name: str = field(default="default", compare=False)

    def __post_init__(self):
        for attr in ("dog_size", "nt", "ns"):
            v = getattr(self, attr)
            if v < 3 or v % 2 == 0:
                raise ValueError(f"{attr} must be odd and at least 3, got {v}")
        if self.train_speeds not in ("square", "polar"):
            raise ValueError(f"train_speeds must be 'square' or 'polar', got {self.train_speeds!r}")
        if self.forest_kind not in ("boosted", "random"):
            raise ValueError(f"forest_kind must be 'boosted' or 'random', got {self.forest_kind!r}")
        if not 0 < self.learning_rate <= 1:
            raise ValueError(f"learning_rate must lie in (0, 1], got {self.learning_rate}")
        try:
            check_noise(self.train_noise, self.train_flicker)
        except ValueError as e:
            raise ValueError(f"train_noise, train_flicker: {e}") from None
        if self.feature not in ("raw", "normalized"):
            raise ValueError(f"feature must be 'raw' or 'normalized', got {self.feature!r}")
        if not 0 < self.dog_band[0] < self.dog_band[1] <= 0.5:
            raise ValueError(f"dog_band must satisfy 0 < low < high <= 0.5, got {self.dog_band}")
        if self.ft_count * self.ft_step >= 0.5 or any(not 0 < f < 0.5 for f in self.fs):
            raise ValueError("frequencies must lie below Nyquist (0.5 cycle per sample)")
        if self.stride < 1 or self.stride & (self.stride - 1):
            raise ValueError(f"stride must be a power of two, got {self.stride}")
        if self.max_depth > 16 or self.max_splits < 1:
            raise ValueError("max_depth must be at most 16 and max_splits at least 1")
        if 2 * self.max_splits + 1 > 1 << self.fx.node_addr_bits:
            raise ValueError(f"{self.max_splits} splits make trees of {2 * self.max_splits + 1} "
                             f"nodes; {self.fx.node_addr_bits}-bit child addresses reach "
                             f"{1 << self.fx.node_addr_bits}")

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    # --- derived: frequencies and features -----------------------------------------
    @cached_property
    def ft_pos(self) -> np.ndarray:
        """Non-negative temporal frequencies, the ones actually filtered."""
        return np.arange(self.ft_count + 1) * self.ft_step

    @cached_property
    def ft(self) -> np.ndarray:
        """All temporal frequencies, ascending: -count*step .. +count*step."""
        return (np.arange(2 * self.ft_count + 1) - self.ft_count) * self.ft_step

    @property
    def n_features(self) -> int:
        """Features per channel: one energy per (fT, fS) pair, index ``iT * len(fs) + iS``."""
        return len(self.ft) * len(self.fs)

    @property
    def n_inputs(self) -> int:
        """Forest inputs per sample: own channel's features (energies, then opponents),
        then the other channel's if crossed."""
        own = self.n_features + (self.ft_count * len(self.fs) if self.opponent else 0)
        return own * (2 if self.cross_channel else 1)

    @cached_property
    def feature_freqs(self) -> np.ndarray:
        """(n_features, 2) array of (fS, fT) for each feature index."""
        ft, fs = np.meshgrid(self.ft, np.asarray(self.fs), indexing="ij")
        return np.stack([fs.ravel(), ft.ravel()], axis=1)

    # --- derived: filter taps ------------------------------------------------------
    @property
    def dog_sigmas(self) -> tuple[float, float]:
        """(centre, surround) sigmas whose half-amplitude frequencies are the band edges."""
        lo, hi = self.dog_band
        return _HALF_POWER / hi, _HALF_POWER / lo

    @cached_property
    def dog_taps(self) -> tuple[np.ndarray, np.ndarray]:
        """1-D taps of the two Gaussians; DoG = g1 (x) g1 - g2 (x) g2 (separable each)."""
        s1, s2 = self.dog_sigmas
        return gauss_taps(self.dog_size, s1), gauss_taps(self.dog_size, s2)

    @cached_property
    def temporal_taps(self) -> np.ndarray:
        """(len(ft_pos), nt) complex Gabor taps, tap ``nt // 2`` at t = 0."""
        return np.stack([gabor_taps(self.nt, f) for f in self.ft_pos])

    @property
    def spatial_sigma(self) -> float:
        return float(self.ns) if self.sigma_s is None else float(self.sigma_s)

    @cached_property
    def gauss_s_taps(self) -> np.ndarray:
        """Spatial Gaussian of Eq. (2): the orthogonal-direction window of each channel."""
        return gauss_taps(self.ns, self.spatial_sigma)

    @cached_property
    def gabor_s_taps(self) -> np.ndarray:
        """(len(fs), ns) complex spatial Gabor taps for +fS (conjugate gives -fS)."""
        return np.stack([gabor_taps(self.ns, f) for f in self.fs])

    # --- derived: geometry, TTC ----------------------------------------------------
    @property
    def margin(self) -> int:
        """Pixels at each frame edge whose flow sees padding (invalid when ``border``)."""
        return self.dog_size // 2 + self.ns // 2 if self.border else 0

    @property
    def smooth(self) -> int:
        """Side of the smoothing window, in grid points (``smooth_size``)."""
        if self.smooth_size is not None:
            return self.smooth_size
        return self.ns if self.stride == 1 else (self.ns // self.stride) | 1

    def grid_shape(self, height: int, width: int) -> tuple[int, int]:
        """``(rows, columns)`` of the probe grid of a ``height x width`` frame:
        ``ceil(height / s), ceil(width / s)``."""
        s = self.stride
        return -(-height // s), -(-width // s)

    def grid(self, a: np.ndarray) -> np.ndarray:
        """The probe-grid samples (rows and columns 0, s, 2s, ...) of the last two axes of
        ``a``: ``a`` itself at stride 1."""
        s = self.stride
        return a if s == 1 else a[..., ::s, ::s]

    @property
    def max_invalid(self) -> int:
        """Largest count of invalid neighbours that still gives a valid smoothed value."""
        return math.floor(self.invalid_fraction * self.smooth**2)

    @property
    def latency(self) -> float:
        """Frames between the newest input frame and the instant the flow describes."""
        return self.nt / 2 if self.latency_frames is None else float(self.latency_frames)

    @property
    def center_offset(self) -> int:
        """Index, within an ``nt``-frame window, of the frame the temporal filter centres on."""
        return self.nt // 2

    @cached_property
    def ttc_table(self) -> np.ndarray:
        """The TTC values (s) of the lookup table: ttc_min .. ttc_max at ttc_step."""
        n = int(round((self.ttc_max - self.ttc_min) / self.ttc_step)) + 1
        return self.ttc_min + self.ttc_step * np.arange(n)

    @cached_property
    def vote_speeds(self) -> np.ndarray:
        n = int(round(2 * self.vote_range / self.vote_step)) + 1
        return np.linspace(-self.vote_range, self.vote_range, n)

    def describe(self) -> dict:
        """Plain-data summary (JSON-safe) of the fields."""
        d = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                v = dataclasses.asdict(v)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
        if "fx" in kw:
            kw["fx"] = Formats.from_dict(kw["fx"])
        return cls(**kw)


#: The default design: the spatial Gauss at sigma_S = NS/3 (not the printed NS, see
#: ``sigma_s``) and the forest trained on frames with the camera's noise (sigma uniform
#: in 0-3 grey levels per sample) and +-5% flicker.  Both chosen on the validation views
#: (``tauflow ablate --ttc``); the figures are in the README (Choices, The forest).
DEFAULT = Config(sigma_s=Config.ns / 3, train_noise=3.0, train_flicker=0.05)

#: The paper's setup exactly: raw energies only, speeds uniform over the square.
#: (A random forest, as the paper's, with the training settings it shipped with.)
PAPER = Config(feature="raw", opponent=False, train_speeds="square", train_affine=0.0,
               forest_kind="random", min_samples_leaf=5, max_features=1.0 / 3.0,
               train_samples=200_000, fx=Formats(feature_bits=24), name="paper")

PRESETS = {"default": DEFAULT, "paper": PAPER}


def small_config(**changes) -> Config:
    """A small configuration for fast tests: NS = 9, NT = 5, two spatial frequencies."""
    base = Config(
        dog_size=9, dog_band=(0.1, 0.3), nt=5, ft_step=0.2, ft_count=1,
        ns=9, fs=(0.15, 0.3), sigma_s=None, n_trees=4, max_splits=31, max_depth=6,
        forest_kind="random", min_samples_leaf=5, max_features=1.0 / 3.0,
        train_samples=4000, name="small",
    )
    return base.replace(**changes)
