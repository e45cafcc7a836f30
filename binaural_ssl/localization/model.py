"""
A trained SSL model: IC weights, MLP weights and the metadata to use them, as .npz + .json.

A model is two files side by side: ``NAME.json`` (metadata: sample rate, angles, filterbank,
thresholds, training recipe, seed) and ``NAME.npz`` (arrays only, read with
``allow_pickle=False``). Loading parses JSON and numbers; it never executes code from the file.
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import zipfile

from binaural_ssl.errors import ModelError
from binaural_ssl.localization.features import FeatureSpec
from binaural_ssl.localization.ic import ICConfig, ICWeights
from binaural_ssl.localization.mlp import MLPWeights, RegressionWeights
from binaural_ssl.model_files import verify_shipped_ssl_model
import numpy as np
import numpy.typing as npt

FORMAT = 'binaural_ssl.ssl_model'
FORMAT_VERSION = 1
MAX_JSON_BYTES = 16 << 20
"""A model's JSON is a few kB; a larger file is refused before it is read."""
MODELS_DIR = Path(__file__).resolve().parents[1] / 'data' / 'models'
DEFAULT_MODEL_NAME = 'kemar_16k'
FULL_CIRCLE_MODEL_NAME = 'kemar_16k_full'
# Largest total of a model's arrays (the shipped ones hold a few MB).
MAX_ARRAY_BYTES = 256 << 20


def default_model_path() -> Path:
    """Return the path of the shipped default KEMAR 16 kHz model (its .json file)."""
    return MODELS_DIR / f'{DEFAULT_MODEL_NAME}.json'


def full_circle_model_path() -> Path:
    """Return the path of the shipped full-circle (24 bins over 360 deg) KEMAR 16 kHz model."""
    return MODELS_DIR / f'{FULL_CIRCLE_MODEL_NAME}.json'


@dataclass(frozen=True)
class SSLModel:
    """
    Everything the localizer needs from training.

    Attributes
    ----------
    spec : FeatureSpec
        Front end (sample rate, filterbank, neurons).
    angles_deg : np.ndarray, shape (K,)
        Head-relative azimuths (REP 103 degrees) of the trained angles, ascending.
    full_circle : bool
        True when the angles cover 360 degrees (front and rear are told apart).
    window_s : float
        Window length of the training windows (the Poisson rates refer to it).
    ic_config : ICConfig
        Pruning thresholds used for the weights.
    ic : ICWeights
        Weights of Eqs. (6)-(8), shape (I, J, K) each.
    softmax_gain : float
        Gain inside the Eq. (9) softmax.
    ic_gain : float
        Gain of the IC-only posterior (no MLP), fitted on the training set.
    mlp : MLPWeights
        The Eq. (10) classifier.
    regression : RegressionWeights or None
        The sub-bin regression head (None in models trained without one, e.g. older files).
    regression_within_deg : float
        The localizer uses the regression head when the posterior's azimuth is within this
        many degrees of the nose.
    metadata : dict
        Recipe, seed, head, training figures (free-form JSON).

    """

    spec: FeatureSpec
    angles_deg: npt.NDArray[np.float64]
    full_circle: bool
    window_s: float
    ic_config: ICConfig
    ic: ICWeights
    softmax_gain: float
    ic_gain: float
    mlp: MLPWeights
    metadata: dict = field(default_factory=dict)
    regression: RegressionWeights | None = None
    regression_within_deg: float = 45.0

    @property
    def sample_rate_hz(self) -> int:
        """Return the sample rate the model was trained for."""
        return self.spec.sample_rate_hz

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``path`` (.json, or a stem) and its .npz sibling; return both paths."""
        json_path, npz_path = _paths(path)
        json_path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {'angles_deg': np.asarray(self.angles_deg, dtype=np.float64),
                  'e_mso': self.ic.e_mso.astype(np.float32),
                  'e_lso': self.ic.e_lso.astype(np.float32),
                  'i_lso': self.ic.i_lso.astype(np.float32)}
        arrays.update(self.mlp.arrays())
        if self.regression is not None:
            arrays.update(self.regression.arrays())
        np.savez_compressed(npz_path, **arrays)
        meta = {'format': FORMAT, 'format_version': FORMAT_VERSION,
                'arrays': npz_path.name,
                'sample_rate_hz': self.spec.sample_rate_hz,
                'feature_spec': self.spec.to_dict(),
                'angles_deg': [float(a) for a in self.angles_deg],
                'full_circle': bool(self.full_circle),
                'window_s': float(self.window_s),
                'ic_config': self.ic_config.to_dict(),
                'softmax_gain': float(self.softmax_gain),
                'ic_gain': float(self.ic_gain),
                'metadata': self.metadata}
        if self.regression is not None:
            meta['regression'] = {'scale_deg': float(self.regression.scale_deg),
                                  'span_deg': float(self.regression.span_deg),
                                  'within_deg': float(self.regression_within_deg)}
        json_path.write_text(json.dumps(meta, indent=1) + '\n', encoding='utf-8')
        return json_path, npz_path


def _paths(path: str | Path) -> tuple[Path, Path]:
    path = Path(path)
    if path.suffix in ('.json', '.npz'):
        path = path.with_suffix('')
    return path.with_suffix('.json'), path.with_suffix('.npz')


def load_model(path: str | Path | None = None) -> SSLModel:
    """
    Load a model from its .json (or .npz, or stem) path; None loads the shipped default.

    Raises ``ModelError`` with one clear line for a missing, corrupt or foreign file.
    """
    json_path, npz_path = _paths(default_model_path() if path is None else path)
    if not json_path.is_file():
        raise ModelError(f'{json_path}: no such model file')
    if json_path.stat().st_size > MAX_JSON_BYTES:
        raise ModelError(f'{json_path}: {json_path.stat().st_size} bytes, not a model file '
                         f'(at most {MAX_JSON_BYTES} bytes)')
    try:
        meta = json.loads(json_path.read_text(encoding='utf-8'))
    except (OSError, ValueError, RecursionError) as exc:   # bad JSON, huge numbers, nesting
        raise ModelError(f'{json_path}: not a model file ({type(exc).__name__}: '
                         f'{str(exc)[:80]})') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise ModelError(f'{json_path}: not a binaural_ssl SSL model (format {FORMAT!r})')
    if meta.get('format_version') != FORMAT_VERSION:
        raise ModelError(f'{json_path}: model format version {meta.get("format_version")} '
                         f'is not supported (expected {FORMAT_VERSION})')
    arrays_name = str(meta.get('arrays', npz_path.name))
    if Path(arrays_name).name != arrays_name or arrays_name in ('.', '..'):
        raise ModelError(f"{json_path}: 'arrays' must name a file beside the model, got "
                         f'{arrays_name!r}')
    npz_path = json_path.parent / arrays_name
    if not npz_path.is_file():
        raise ModelError(f'{npz_path}: the model arrays file is missing')
    verify_shipped_ssl_model(json_path, npz_path)
    arrays = read_arrays(npz_path)
    if not isinstance(meta.get('full_circle'), bool):      # bool('false') is True
        raise ModelError(f"{json_path}: 'full_circle' must be true or false, got "
                         f'{str(meta.get("full_circle"))[:40]!r}')
    try:
        spec = FeatureSpec.from_dict(meta['feature_spec'])
        ic_config = ICConfig(**meta['ic_config'])
        mlp = MLPWeights.from_arrays(arrays)
        regression, within = None, 45.0
        if 'regression' in meta:      # absent from models without the head (older files)
            head = meta['regression']
            regression = RegressionWeights.from_arrays(
                arrays, scale_deg=float(head['scale_deg']), span_deg=float(head['span_deg']))
            within = float(head['within_deg'])
        model = SSLModel(
            spec=spec, angles_deg=arrays['angles_deg'].astype(np.float64),
            full_circle=bool(meta['full_circle']), window_s=float(meta['window_s']),
            ic_config=ic_config,
            ic=ICWeights(e_mso=arrays['e_mso'].astype(np.float64),
                         e_lso=arrays['e_lso'].astype(np.float64),
                         i_lso=arrays['i_lso'].astype(np.float64)),
            softmax_gain=float(meta['softmax_gain']), ic_gain=float(meta['ic_gain']),
            mlp=mlp, metadata=dict(meta.get('metadata', {})), regression=regression,
            regression_within_deg=within)
    except (KeyError, TypeError, ValueError, OSError) as exc:
        raise ModelError(f'{json_path}: corrupt or incomplete model ({exc})') from None
    _check_shapes(model, json_path)
    _check_values(model, meta, json_path)
    return model


def read_arrays(npz_path: Path, *, max_bytes: int = MAX_ARRAY_BYTES) -> dict[str, np.ndarray]:
    """
    Read every array of a model's .npz, checked before anything is allocated.

    Each member must be a ``.npy`` of a plain numeric dtype (no objects, no pickles) whose
    declared size, and the sum of them, stay under ``max_bytes``; a member that inflates
    beyond what its header declares is refused by the zip reader. One ``ModelError`` line.
    """
    try:
        with zipfile.ZipFile(npz_path) as archive:
            members = [m for m in archive.infolist() if not m.is_dir()]
            total = 0
            for member in members:
                with archive.open(member) as stream:
                    version = np.lib.format.read_magic(stream)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(stream)
                if dtype.hasobject or dtype.kind not in 'biuf':
                    raise ModelError(f'{npz_path}: corrupt model arrays: {member.filename} holds '
                                     f'{dtype} values, not numbers')
                size = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                total += max(size, member.file_size)
                if total > max_bytes:
                    raise ModelError(f'{npz_path}: corrupt model arrays: {member.filename} makes '
                                     f'them larger than {max_bytes >> 20} MiB')
        with np.load(npz_path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except ModelError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelError(f'{npz_path}: corrupt model arrays ({exc})') from None


def _check_values(model: SSLModel, meta: dict, where: Path) -> None:
    """Refuse NaN or infinite numbers, and angles that disagree between the two files."""
    scalars = {'softmax_gain': model.softmax_gain, 'ic_gain': model.ic_gain,
               'window_s': model.window_s}
    for name, value in scalars.items():
        if not math.isfinite(value) or value <= 0.0:
            raise ModelError(f'{where}: {name} must be a positive finite number, got {value}')
    arrays = {'angles_deg': model.angles_deg, 'e_mso': model.ic.e_mso, 'e_lso': model.ic.e_lso,
              'i_lso': model.ic.i_lso, **model.mlp.arrays()}
    if model.regression is not None:
        arrays.update(model.regression.arrays())
    if model.regression is not None:      # they scale, or gate, every frontal estimate
        head = {'scale_deg': (model.regression.scale_deg, 360.0),
                'span_deg': (model.regression.span_deg, 180.0),
                'within_deg': (model.regression_within_deg, 180.0)}
        for name, (value, high) in head.items():
            if not 0.0 < value <= high:     # also False for NaN
                raise ModelError(f'{where}: regression {name} must be in (0, {high:g}] deg, '
                                 f'got {value}')
    for name, values in arrays.items():
        if not np.all(np.isfinite(values)):
            raise ModelError(f'{where}: the array {name} holds NaN or infinite values')
    declared = meta.get('angles_deg')
    if declared is not None and (np.shape(declared) != model.angles_deg.shape or not np.allclose(
            np.asarray(declared, dtype=np.float64), model.angles_deg)):
        raise ModelError(f'{where}: the {np.size(declared)} angles of the .json do not match '
                         f'the {model.angles_deg.size} of its arrays')


def _check_shapes(model: SSLModel, where: Path) -> None:
    n_ch, n_j, n_k = model.spec.n_channels, model.spec.n_neurons, model.angles_deg.size
    for name in ('e_mso', 'e_lso', 'i_lso'):
        shape = getattr(model.ic, name).shape
        if shape != (n_ch, n_j, n_k):
            raise ModelError(f'{where}: {name} has shape {shape}, expected {(n_ch, n_j, n_k)}')
    if model.mlp.w1.shape[1] != n_ch * n_k or model.mlp.w2.shape[0] != n_k:
        raise ModelError(f'{where}: MLP shapes {model.mlp.w1.shape}/{model.mlp.w2.shape} do '
                         f'not match {n_ch} channels x {n_k} angles')
    reg = model.regression
    if reg is not None and (reg.w1.shape[1] != n_ch * n_k + n_k or reg.w2.shape[0] != 1
                            or reg.input_mean.shape != (n_ch * n_k + n_k,)):
        raise ModelError(f'{where}: regression head shapes {reg.w1.shape}/{reg.w2.shape} do '
                         f'not match {n_ch} channels x {n_k} angles')
