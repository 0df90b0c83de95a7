"""Shared plumbing of the ``lfnet-*`` console scripts: where the Hydra configs live, preset groups, and
turning user errors into one line on stderr with exit code 2 instead of a traceback.

The configs live in ``conf/`` at the repository top level (found next to the installed ``lfnet`` package in an
editable install, or in ``lfnet/conf`` when packaged; ``LFNET_CONF_DIR`` overrides both), so every command
works from any working directory.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

__all__ = ["compose", "conf_dir", "fail", "output_dir", "register", "run"]

#: config name → (group name on the command line, folder of its options under conf/)
PRESET_GROUPS: dict[str, tuple[str, str]] = {"generate": ("preset", "generate")}


def conf_dir() -> Path:
    """The Hydra config folder.

    Raises:
        FileNotFoundError: when none is found.
    """
    import lfnet

    here = Path(lfnet.__file__).resolve().parent
    candidates = [Path(os.environ["LFNET_CONF_DIR"])] if os.environ.get("LFNET_CONF_DIR") else []
    candidates += [here.parent / "conf", here / "conf"]
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    raise FileNotFoundError(f"no Hydra config folder found (tried {', '.join(map(str, candidates))})")


def output_dir(cfg: DictConfig, default: str | None = None) -> Path:
    """A command's output folder, the one rule for every command: ``out=DIR`` when given, else the Hydra run
    folder, else (called from Python outside a Hydra app) ``{default}/<date>/<time>``; created if needed.

    Raises:
        ValueError: outside a Hydra app with neither ``out`` nor ``default``.
    """
    out = cfg.get("out")
    if not out:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            out = HydraConfig.get().runtime.output_dir
        elif default:
            out = Path(default) / time.strftime("%Y-%m-%d/%H-%M-%S")
        else:
            raise ValueError("no output folder: set out=DIR")
    path = Path(str(out)).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    return path


def _or(value, default):
    """``${lfnet_or:a,b}``: ``a`` unless it is null or empty, else ``b``."""
    return default if value in (None, "", "None", "null") else value


def register(config_name: str) -> None:
    """Register the resolvers and the preset group of ``config_name`` (idempotent).

    A preset group (``preset=NAME`` on the command line) is read from ``conf/{folder}/NAME.yaml`` and merged
    at the top level of the config (package ``_global_``), after the command's own yaml.
    """
    from hydra.core.config_store import ConfigStore

    if not OmegaConf.has_resolver("lfnet_or"):
        OmegaConf.register_new_resolver("lfnet_or", _or)
    if config_name in PRESET_GROUPS:
        group, folder = PRESET_GROUPS[config_name]
        cs = ConfigStore.instance()
        for path in sorted((conf_dir() / folder).glob("*.yaml")):
            cs.store(group=group, name=path.stem, node=OmegaConf.load(path), package="_global_")


def preset_names(config_name: str) -> list[str]:
    """The options of a command's preset group."""
    if config_name not in PRESET_GROUPS:
        return []
    return sorted(p.stem for p in (conf_dir() / PRESET_GROUPS[config_name][1]).glob("*.yaml"))


def compose(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """Compose a command's config as its console script would (for tests and notebooks)."""
    from hydra import compose as _compose
    from hydra import initialize_config_dir

    register(config_name)
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name=config_name):
        return _compose(config_name, overrides=list(overrides))


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` (one line) to stderr and exit."""
    text = " ".join(line.strip() for line in str(message).splitlines() if line.strip())
    print(f"error: {text}", file=sys.stderr)
    sys.exit(code)


def _precheck(config_name: str, args: Sequence[str]) -> None:
    """Reject unknown presets and overrides that do not compose, before Hydra prints a multi-line report."""
    if config_name in PRESET_GROUPS:
        group = PRESET_GROUPS[config_name][0]
        known = preset_names(config_name)
        for a in args:
            key, sep, value = a.lstrip("+~").partition("=")
            if sep and key == group:
                for choice in value.split(","):
                    if choice not in known:
                        fail(f"unknown {group} {choice!r}; known: {', '.join(known)}")
    if any(a.startswith("-") for a in args):  # --multirun, --cfg, --help …: leave them to Hydra
        return
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        compose(config_name, args)
    except (HydraException, OmegaConfBaseException, ValueError) as exc:
        fail(str(exc))


def run(task: Callable[[DictConfig], object], config_name: str, argv: Sequence[str] | None = None) -> None:
    """Run ``task(cfg)`` as a Hydra app on the config ``conf/{config_name}.yaml``.

    ``ValueError`` and ``FileNotFoundError`` raised by the task (bad settings, missing files, corrupt data
    sets, a run refused by its cost estimate) become ``error: …`` on one line and exit code 2; so does an
    allocator's failure (``MemoryError``, torch's "not enough memory" / "out of memory" ``RuntimeError``,
    :func:`lfnet.stability.cost.is_out_of_memory`).
    """
    import hydra

    args = list(sys.argv[1:] if argv is None else argv)
    register(config_name)
    _precheck(config_name, args)

    def _task(cfg: DictConfig) -> None:
        from lfnet.stability.cost import is_out_of_memory, out_of_memory_message

        try:
            task(cfg)
        except (ValueError, FileNotFoundError) as exc:
            fail(str(exc))
        except (MemoryError, RuntimeError) as exc:  # an allocator's failure: one line, never a traceback
            if not is_out_of_memory(exc):
                raise
            fail(out_of_memory_message(exc))

    main = hydra.main(config_path=str(conf_dir()), config_name=config_name, version_base="1.3")(_task)
    old = sys.argv
    sys.argv = [old[0] if old else config_name, *args]
    try:
        main()
    finally:
        sys.argv = old
