"""Every public callable documents its parameters (after python-control's docstrings_test).

For each name in ``mtcontrol.__all__`` that is a function or a class, and for each public
method that a class defines in this package, the numpydoc ``Parameters`` section of the
docstring must name every parameter of the signature (``self``/``cls``, ``*args`` and
``**kwargs`` excepted), and must not name parameters the signature lacks.  A class's
constructor is documented in the class docstring: ``Parameters``, or for a dataclass
(whose constructor arguments are its fields) ``Attributes``.
"""

import dataclasses
import inspect
import re

import pytest

import mtcontrol

#: Known docstring gaps: "module.qualname" -> the parameters the docstring misses or
#: names wrongly.  Each is an xfail(strict=True): fixing a docstring makes its test
#: XPASS (fail), and the entry must then be removed.
KNOWN_GAPS = {
    "mtcontrol.controller.NeuralController.pre_activation": "missing x, d",
    "mtcontrol.controller.NeuralController.dynamics": "missing x, u, d",
    "mtcontrol.controller.NeuralController.output": "missing x",
    "mtcontrol.controller.NeuralController.gains": "missing d, x_eq",
    "mtcontrol.controller.NeuralController.linearized_matrix": "missing D",
    "mtcontrol.controller.NeuralController.linearize": "missing d, x_eq, name",
    "mtcontrol.controller.NeuralController.bias_for_pre_activation": "missing z",
    "mtcontrol.controller.NeuralController.to_nlsys": "missing d, x_eq, name",
    "mtcontrol.controller.EquilibriumInfo": "missing x, method, converged, iterations, residual",
    "mtcontrol.targets.Target": "missing A, B, C",
    "mtcontrol.targets.Plant": "missing A, B, C",
    "mtcontrol.targets.as_target": "missing system, label",
    "mtcontrol.targets.as_targets": "missing targets",
    "mtcontrol.targets.as_plant": "missing system, label",
    "mtcontrol.targets.h2_norm_squared": "missing target",
    "mtcontrol.targets.to_statespace": "missing target, name",
    "mtcontrol.io.load_targets": "missing path",
    "mtcontrol.io.save_targets": "missing path, targets",
    "mtcontrol.objective.task_costs": "missing W, B, C, D, targets",
    "mtcontrol.adaptation.adapt": "missing progress",
    "mtcontrol.results.FitResult.from_objective": "missing objective, theta, method, seed, "
                                                  "converged, nit, history, start_time, info",
    "mtcontrol.results.FitResult.from_dict": "missing data",
    "mtcontrol.results._Persistent.save": "missing path",
    "mtcontrol.results._Persistent.load": "missing path",
    "mtcontrol.results.AdaptResult.from_dict": "missing data",
    "mtcontrol.bounds.trivial_bound": "missing targets",
    "mtcontrol.bounds.impulse_lower_bound": "missing targets",
    "mtcontrol.loops.feedback_loop": "missing name",
    "mtcontrol.loops.neural_loop": "missing plant, neural, d, D, name",
    "mtcontrol.loops.loops": "missing result, plants, desired",
    "mtcontrol.loops.loop_errors": "missing result, plants",
    "mtcontrol.lti.spectral_abscissa": "missing loop",
    "mtcontrol.simulation.nonlinear_impulse_response": "missing input",
    "mtcontrol.activation.softplus": "missing s",
    "mtcontrol.activation.sigmoid": "missing s",
    "mtcontrol.activation.logit": "missing p",
    "mtcontrol.activation.softplus_inverse": "missing y",
}

SKIP_PARAMS = {"self", "cls"}


def section(doc, title):
    """Names documented in the numpydoc section ``title`` of ``doc``, or None if absent.

    A section is a line ``title`` underlined by dashes; it ends at the next such header.
    Its entries are the lines at the header's indentation, ``name : type`` or a bare
    ``name``; one entry may name several parameters (``rtol, atol : float``).
    """
    lines = inspect.cleandoc(doc).splitlines()
    for k in range(len(lines) - 1):
        if lines[k].strip() == title and re.fullmatch(r"\s*-{3,}\s*", lines[k + 1]):
            indent = len(lines[k]) - len(lines[k].lstrip())
            break
    else:
        return None
    names = []
    body = lines[k + 2:]
    for j, line in enumerate(body):
        if not line.strip():
            continue
        if j + 1 < len(body) and re.fullmatch(r"\s*-{3,}\s*", body[j + 1]):
            break                                   # the next section's header
        if len(line) - len(line.lstrip()) != indent:
            continue                                # a description line
        head = line.split(" : ", 1)[0].rstrip(" :")
        names += [n.strip().lstrip("*") for n in head.split(",") if n.strip()]
    return names


def signature_params(func):
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):                 # builtins without a signature
        return []
    return [p.name for p in sig.parameters.values()
            if p.name not in SKIP_PARAMS
            and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _defined_here(obj):
    return getattr(obj, "__module__", "").split(".")[0] == "mtcontrol"


def public_callables():
    """``(id, callable, signature owner, section titles)`` for every checked callable,
    each function object once (methods inherited by several public classes included)."""
    seen, out = set(), []

    def add(key, obj, func, titles):
        if id(func) not in seen:
            seen.add(id(func))
            out.append((key, obj, func, titles))

    for name in mtcontrol.__all__:
        obj = getattr(mtcontrol, name)
        if inspect.isclass(obj):
            titles = ("Attributes", "Parameters") if dataclasses.is_dataclass(obj) \
                else ("Parameters",)
            init = obj.__init__
            # The constructor: documented in the class docstring (exceptions and other
            # classes without an __init__ of their own take *args only).
            add(f"{obj.__module__}.{obj.__qualname__}", obj,
                init if _defined_here(init) or dataclasses.is_dataclass(obj) else obj,
                titles)
            # Public methods as the class resolves them (an override hides its base's),
            # where the method is defined in this package.
            attrs = {a for k in obj.__mro__ if _defined_here(k) for a in vars(k)}
            for attr in sorted(a for a in attrs if not a.startswith("_")):
                raw = inspect.getattr_static(obj, attr)
                func = raw.__func__ if isinstance(raw, (classmethod, staticmethod)) else raw
                if inspect.isfunction(func) and _defined_here(func):
                    add(f"{func.__module__}.{func.__qualname__}", func, func, ("Parameters",))
        elif callable(obj):
            add(f"{obj.__module__}.{obj.__qualname__}", obj, obj, ("Parameters",))
    return out


CALLABLES = public_callables()


def gaps(doc_owner, func, titles):
    """Parameters missing from the docstring and documented names not in the signature."""
    params = signature_params(func)
    doc = inspect.getdoc(doc_owner) or ""
    documented = []
    for title in titles:
        documented += section(doc, title) or []
    missing = [p for p in params if p not in documented]
    extra = [n for n in documented if n not in params]
    # A dataclass's Attributes may also describe properties; only fields must match.
    if dataclasses.is_dataclass(doc_owner):
        extra = [n for n in extra if not isinstance(getattr(doc_owner, n, None), property)]
    return missing, extra


def _param(key, obj, func, titles):
    marks = ()
    if key in KNOWN_GAPS:
        marks = pytest.mark.xfail(strict=True, reason=f"docstring incomplete: {KNOWN_GAPS[key]}")
    return pytest.param(obj, func, titles, id=key, marks=marks)


@pytest.mark.parametrize("obj, func, titles", [_param(*c) for c in CALLABLES])
def test_every_parameter_is_documented(obj, func, titles):
    missing, extra = gaps(obj, func, titles)
    assert not missing, f"parameters not in the docstring's {titles[0]}: {missing}"
    assert not extra, f"documented but not in the signature: {extra}"


@pytest.mark.parametrize("key, obj", [(c[0], c[1]) for c in CALLABLES],
                         ids=[c[0] for c in CALLABLES])
def test_every_public_callable_has_a_docstring(key, obj):
    assert (inspect.getdoc(obj) or "").strip(), key


def test_known_gaps_name_checked_callables():
    # A stale entry (renamed or removed callable) would otherwise linger unnoticed.
    assert set(KNOWN_GAPS) <= {c[0] for c in CALLABLES}


def test_the_parser_reads_numpydoc_sections():
    doc = """Summary.

    Parameters
    ----------
    x : float
        Described here, with a line ``y : int`` that is not an entry.
    rtol, atol : float
    *args
        Stars are dropped.
    flag

    Returns
    -------
    z : float
    """
    assert section(doc, "Parameters") == ["x", "rtol", "atol", "args", "flag"]
    assert section(doc, "Returns") == ["z"]
    assert section(doc, "Raises") is None
