"""Request and response bodies of the API, one model per direction (`...In`, `...Public`).

docs/API.md describes the same shapes in words; keep the two in step.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from multinet.frame_marks import MAX_REASON_CHARS

JobKind = Literal["sample", "train", "experiment", "evaluate", "export", "validate", "dagger",
                  "export-model", "import"]
JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
Camera = Literal["left", "right"]
MAX_FRAME = 2**31 - 1  # larger indices are refused as 422 before any lookup


class BodyIn(BaseModel):
    """What every request body is built on: numbers are finite.

    Python's JSON parser reads `NaN`, `Infinity` and `1e400` (inf) as floats; a float field
    would take them into a label edit, a job's parameters or a drive, and an int field's
    refusal echoed them into a 422 that JSON cannot encode (a 500, issue 25). Here a float field
    refuses them as a 422 with its reason, whatever model it is in.
    """

    model_config = ConfigDict(allow_inf_nan=False)


class ErrorPublic(BaseModel):
    """Every error: `detail` says what was wrong; request validation errors list `errors` too."""

    detail: str
    errors: list[dict[str, Any]] | None = None


class HealthPublic(BaseModel):
    status: Literal["ok"]
    version: str
    workspace: str
    runs: int
    jobs_running: int


class SegmentPublic(BaseModel):
    start: int
    stop: int
    mode: str


class RunPublic(BaseModel):
    name: str
    frames: int
    duration_s: float
    mode_seconds: dict[str, float]
    corrections: int
    correction_segments: list[tuple[int, int]]
    autonomy: float | None
    width: int
    height: int
    frame_rate: float
    labels_version: int
    run_id: str
    source: str
    error: str | None = None
    condition: str = ""  # the root attribute `condition` (day, night-wet, ...), if recorded
    created: str = ""  # the root attribute `created`, ISO 8601 UTC


class RunDetailPublic(RunPublic):
    attrs: dict[str, Any]
    encoding: str
    behavioral_names: list[str]
    operation_names: list[str]
    behavioral_segments: list[SegmentPublic]
    operation_segments: list[SegmentPublic]
    datasets: list[str]


class SignalsPublic(BaseModel):
    timestamps: list[float]
    steer: list[float]
    motor: list[float]
    behavioral: list[int]
    recorded_behavioral: list[int]
    operation: list[int]
    behavioral_names: list[str]
    operation_names: list[str]
    labels_version: int
    speed: list[float] | None = Field(
        None, description="the car's speed at each frame, m/s (`/sim/speed`); null where the run "
        "records none, or none usable: another shape or dtype, other units, a value not finite")


class LabelEditPublic(BaseModel):
    """One undoable edit; `kind` says which: a mode edit has `mode`, an exclusion `reason`,
    a review mark `reviewed` (an inclusion has neither)."""

    kind: Literal["mode", "exclude", "include", "review"] = "mode"
    start: int
    stop: int
    mode: str | None = None
    reason: str | None = None
    reviewed: bool | None = None
    made_on: int
    at: str


class ExclusionPublic(BaseModel):
    """Frames [start, stop) excluded from training and evaluation, and why."""

    start: int
    stop: int
    reason: str


class FrameRangePublic(BaseModel):
    start: int
    stop: int


class LabelsPublic(BaseModel):
    run: str
    version: int
    frames: int
    edits: list[LabelEditPublic]
    segments: list[SegmentPublic]
    folded_edits: int = Field(
        0, description="older edits folded into the labels: kept in effect, no longer undoable"
    )
    exclusions: list[ExclusionPublic] = Field(
        default_factory=list, description="excluded frame ranges, in frame order"
    )
    reviewed: list[FrameRangePublic] = Field(
        default_factory=list, description="reviewed moments as maximal frame ranges"
    )


class LabelEditIn(BodyIn):
    """Frames [start, stop) become `mode`; `version` is the labels version the edit was made on."""

    start: int = Field(ge=0, le=MAX_FRAME)
    stop: int = Field(ge=0, le=MAX_FRAME)
    mode: str = Field(min_length=1, max_length=32, examples=["furtive"])
    version: int = Field(ge=0, le=MAX_FRAME)


class LabelUndoIn(BodyIn):
    version: int = Field(ge=0, le=MAX_FRAME)


class ExclusionIn(BodyIn):
    """Exclude frames [start, stop) from the data (or with `include`, take them back)."""

    start: int = Field(ge=0, le=MAX_FRAME)
    stop: int = Field(ge=0, le=MAX_FRAME)
    reason: str = Field("", max_length=MAX_REASON_CHARS, examples=["camera covered"])
    include: bool = Field(False, description="take the frames back in: clear any exclusion")
    version: int = Field(ge=0, le=MAX_FRAME)


class ReviewIn(BodyIn):
    """Mark moments [start, stop) reviewed (or, with reviewed false, not reviewed)."""

    start: int = Field(ge=0, le=MAX_FRAME)
    stop: int = Field(ge=0, le=MAX_FRAME)
    reviewed: bool = True
    version: int = Field(ge=0, le=MAX_FRAME)


class EnginePublic(BaseModel):
    path: Literal["int8", "fp32"]  # onnxruntime int8 (its gate passed) or fp32 PyTorch
    reason: str
    gate: dict[str, Any] | None = None  # the gate's figures against fp32, once it ran


class ModelPublic(BaseModel):
    name: str
    kind: str
    modes: list[str]
    epoch: int | None = None
    metrics: dict[str, Any] = {}
    meta: dict[str, Any] = {}
    error: str | None = None
    color: str | None = None  # viewer.palette.model_colors over the workspace's model names
    engine: EnginePublic | None = None  # which path predicts (int8 or fp32) and why
    provenance: dict[str, Any] | None = None  # the labels it trained on (multinet.provenance)
    labels_changed: bool | None = None  # null: trained before models recorded provenance
    changed_runs: list[str] = []  # runs whose labels differ now (or that are gone)
    shipped: bool = False  # one of the sample models shipped with the code (compared by default)


class PredictionWindowPublic(BaseModel):
    start: int  # the first frame of the window asked for (clipped to the run)
    stop: int  # one past the last
    values: list[list[float] | None]  # per frame of the window: its 20 values, None: not yet
    stride: int
    offsets: list[int]  # as in PredictionsPublic


class PredictionsComputing(BaseModel):
    status: Literal["computing"]
    progress: float
    model: str
    run: str
    window: PredictionWindowPublic | None = None  # the frames asked for, as far as done


class PredictionsPublic(BaseModel):
    status: Literal["ready"]
    model: str
    run: str
    labels_version: int
    frames: int
    values: list[list[float] | None]  # one row of 10 steer then 10 motor per frame
    stride: int  # frames between a moment's predicted steps
    offsets: list[int]  # prediction k of moment t belongs to frame t + offsets[k]
    error: list[float | None]  # per moment: mean squared error of the 10th steer and motor
    split: list[Literal["train", "val"] | None]  # the model's split; None: no usable moment


class MomentPredictionPublic(BaseModel):
    model: str
    frame: int
    mode: str
    steer: list[float]
    motor: list[float]
    frames: list[int]  # the 10 frames the values belong to


class LossPublic(BaseModel):
    loss: float | None  # (steer + motor) / 2; None when n is 0
    steer: float | None  # MSE of the 10th steer value
    motor: float | None  # MSE of the 10th motor value
    n: int  # moments scored


class WorstMomentPublic(BaseModel):
    frame: int
    error: float
    model: str


class ModelScorePublic(BaseModel):
    kind: str
    color: str
    losses: dict[str, LossPublic]  # per behavioral mode of the run, and "all"
    worst: list[WorstMomentPublic]
    note: str | None = None


class DisagreementMomentPublic(BaseModel):
    frame: int
    score: float


class DisagreementPublic(BaseModel):
    models: list[str]
    top: list[DisagreementMomentPublic]
    values: list[float | None] = Field(description=(
        "at every frame t, the two models' disagreement on moment t (`multinet.predict."
        "disagreement`, whatever the split); null where either has no finite value"))


class ScoresComputing(BaseModel):
    status: Literal["computing"]
    progress: dict[str, float]
    run: str


class ScoresPublic(BaseModel):
    status: Literal["ready"]
    run: str
    split: Literal["train", "val", "all"]
    labels_version: int
    modes: list[str]
    models: dict[str, ModelScorePublic]
    delta_loss_percent: dict[str, float | None] | None
    disagreement: DisagreementPublic | None
    note: str | None = None


class PalettePublic(BaseModel):
    ground_truth: str
    models: list[str]
    behavioral: dict[str, str]
    operation: dict[str, str]
    fallback: str
    excluded: str = Field(description="the hatch over excluded frames on the timeline")
    saliency: str  # saliency maps are drawn in this colour, alpha = how much a pixel mattered
    markers: dict[str, str] = Field(default_factory=dict,
                                    description="the timeline's marker lanes, by lane")


class PathPublic(BaseModel):
    steer: list[float]
    motor: list[float]
    path: list[tuple[float, float]]  # car frame, metres: x forward, y left
    pixels: list[tuple[float, float] | None]  # left camera, None behind the camera


class TrajectoriesPublic(BaseModel):
    frame: int
    dt: float
    scale: float = 1.0  # pixels drawn this many times as long (the `min_px` asked); metres are not
    ground_truth: PathPublic | None
    models: dict[str, PathPublic]


class JobIn(BodyIn):
    kind: JobKind
    params: dict[str, str | int | float | bool | None | list[str | int | float]] = Field(
        default_factory=dict, examples=[{"epochs": 2, "seed": 0}]
    )


class JobRulesPublic(BaseModel):
    # kind -> its default batch size; `moments_per_epoch` must be at least the batch size
    batch_size_default: dict[str, int]
    moments_per_epoch_min: Literal["batch_size"] = "batch_size"


class JobPublic(BaseModel):
    id: str
    kind: JobKind
    state: JobState
    progress: float
    message: str
    params: dict[str, Any]
    created: str
    started: str | None
    finished: str | None
    exit_code: int | None
    pid: int | None
    result: dict[str, Any] | None
    log_tail: str | None


class RecordingPublic(BaseModel):
    name: str
    size: int
    modified: str


class RecordingIn(BodyIn):
    run: str = Field(min_length=1, max_length=128)
    models: list[str] = Field(default_factory=list, max_length=8)
    saliency: str | None = Field(None, min_length=1, max_length=128,
                                 description="add this model's saliency maps as an image layer")


class ExportIn(BaseModel):
    run: str = Field(min_length=1, max_length=128)
    format: Literal["rrd", "mcap", "donkeycar", "lerobot"]
    models: list[str] = Field(default_factory=list, max_length=8,
                              description="rrd, mcap: these models' predictions")
    codec: Literal["av1", "h264"] | None = Field(None, description="lerobot: the videos' codec")


class ExportPublic(BaseModel):
    name: str  # in exports/: a file (.rrd, .mcap) or a folder (a tub, a LeRobot dataset)
    folder: bool
    size: int
    modified: str


class ImportEntryPublic(BaseModel):
    name: str
    path: str  # as the path box shows it, from ~
    folder: bool
    source: str | None  # the importer that reads it, if any


class ImportBrowsePublic(BaseModel):
    folder: str
    entries: list[ImportEntryPublic]


class ImportPreviewPublic(BaseModel):
    source: str
    path: str
    map: dict[str, str]  # role -> topic or feature the import would use
    lines: list[str]  # `import SOURCE --list`'s output


class ResultFilePublic(BaseModel):
    name: str
    size: int
    type: str


class ResultPublic(BaseModel):
    name: str
    files: list[ResultFilePublic]


class ViewerPublic(BaseModel):
    available: bool
    url: str | None
    reason: str | None
    generation: int | None = None  # bumped when the viewer shows a new run: reload the iframe


class SelectionPublic(BaseModel):
    run: str
    frame: int
    models: list[str]
    counterfactual: bool = False


class ViewsPublic(BaseModel):
    rerun: ViewerPublic
    viser: ViewerPublic
    selection: SelectionPublic | None


class ViewSelectIn(BodyIn):
    run: str = Field(min_length=1, max_length=128)
    frame: int = Field(ge=0, le=MAX_FRAME)
    models: list[str] = Field(default_factory=list, max_length=8)
    counterfactual: bool = Field(False, description="also the first model under every mode")


# ---------------------------------------------------------------------------- live drives

DriveModeName = Literal["direct", "follow", "furtive"]


class DriveStartIn(BodyIn):
    model: str | None = Field(None, max_length=128,
                              description="a model from GET /models; null: the person drives")
    mode: DriveModeName = "direct"
    world_seed: int = Field(0, ge=0, le=2**31 - 1)
    condition: str = Field("day", max_length=32, examples=["day", "night-wet"])
    seed: int = Field(0, ge=0, le=2**31 - 1)
    start_s: float | None = Field(None, ge=0, le=10_000)
    safety: bool = True
    max_seconds: float = Field(600.0, gt=0, le=3600)
    unattended_s: float = Field(
        30.0, ge=0.5, le=3600,
        description="the drive ends after this long with no tab steering or watching it")
    second_model: str | None = Field(
        None, max_length=128, description="a model asked about every moment the driving model "
        "sees; their disagreement is the gauge (null: no gauge)")
    cue_threshold: float | None = Field(
        None, gt=0, le=10, description="the cue is on while the disagreement is at least this")
    cue_window_s: float = Field(
        2.0, gt=0, le=60, description="a takeover this soon after a cue counts as prompted")


class DriveModeIn(BodyIn):
    mode: DriveModeName
    token: str = Field(max_length=64)


class DriveStopIn(BodyIn):
    token: str = Field(max_length=64)


class DriveRetrainIn(BodyIn):
    model: str = Field(max_length=128, description="the model that drove (its kind is kept)")
    epochs: int = Field(2, ge=1, le=100)
    moments_per_epoch: int | None = Field(None, ge=1, le=10_000_000)
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")  # names.py: 64
    fine_tune: bool = Field(
        True, description="start from the weights of the model that drove (the paper's DAgger); "
                          "false: train a fresh model of its kind")


class FindingPublic(BaseModel):
    """One finding of the health report: frames [start, stop) of `run`, their mode, and why."""

    kind: Literal["still", "jerk", "gap", "flicker", "lead", "speed"]
    start: int
    stop: int
    mode: str
    message: str


class ModeHealthPublic(BaseModel):
    mode: str
    seconds: float
    usable_moments: int
    correction_seconds: float
    findings: int


class RunHealthPublic(BaseModel):
    run: str
    frames: int
    seconds: float
    usable_moments: int
    corrections: int
    corrections_per_minute: float
    correction_seconds: float
    excluded_frames: int
    modes: list[ModeHealthPublic]
    findings: list[FindingPublic]


class UnreadablePublic(BaseModel):
    run: str
    error: str


class HealthReportPublic(BaseModel):
    """The workspace's health: every run's report, totals per mode, findings per kind."""

    runs: list[RunHealthPublic]
    modes: list[ModeHealthPublic]
    counts: dict[str, int]
    unreadable: list[UnreadablePublic]
    thresholds: dict[str, float]
