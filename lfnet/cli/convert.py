"""``lfnet-convert IN OUT [overwrite=true] [chunk=64]``: any volume lfnet reads (NIfTI, NRRD, MetaImage, DICOM, .inv3,
.npy, OME-Zarr) as an OME-NGFF 0.5 pyramid (Zarr v3, sharded, 2× mean levels), written slab by slab with a progress
bar (:func:`lfnet.io.ome_zarr.write.write_ome_zarr`). The file's own intensities are kept (HU stay HU), in lfnet's world
orientation, with its spacing. Errors are one line (exit code 2); nothing is left half-written."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

__all__ = ["convert", "main"]

USAGE = "usage: lfnet-convert IN OUT [overwrite=true] [chunk=64]"


def convert(src: str, out: str, overwrite: bool = False, chunk: int = 64) -> dict:
    """Convert ``src`` into the OME-Zarr folder ``out``; returns ``{"out", "levels", "shape", "seconds"}``."""
    from lfnet.io.ome_zarr.read import open_pyramid
    from lfnet.io.ome_zarr.write import write_ome_zarr

    t0 = time.perf_counter()
    write_ome_zarr(src, out, overwrite=overwrite, chunk=chunk)
    pyr = open_pyramid(out)
    return {"out": str(out), "levels": [list(lv.shape) for lv in pyr.levels], "shape": list(pyr.levels[0].shape),
            "seconds": time.perf_counter() - t0}  # fmt: skip


def _parse(argv: Sequence[str]) -> tuple[list[str], dict]:
    positional, options = [], {"overwrite": False, "chunk": 64}
    for arg in argv:
        if "=" in arg and not arg.startswith("="):
            key, value = arg.split("=", 1)
            if key not in options:
                raise ValueError(f"unknown option {key!r}; known: {', '.join(options)}. {USAGE}")
            if key == "overwrite":
                if value.lower() not in ("true", "false"):
                    raise ValueError(f"overwrite must be true or false; got {value!r}")
                options[key] = value.lower() == "true"
            else:
                try:
                    options[key] = int(value)
                except ValueError:
                    raise ValueError(f"chunk must be a whole number of voxels; got {value!r}") from None
                if options[key] < 8:
                    raise ValueError(f"chunk must be at least 8 voxels; got {value}")
        else:
            positional.append(arg)
    if len(positional) != 2:
        raise ValueError(f"expected IN and OUT, got {len(positional)} argument(s). {USAGE}")
    return positional, options


def main(argv: Sequence[str] | None = None) -> None:
    from lfnet.config.hydra import fail

    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in ("-h", "--help"):
        print(__doc__.split("\n\n")[0] + "\n" + USAGE)
        return
    try:
        (src, out), options = _parse(args)
        summary = convert(src, out, **options)
    except (ValueError, FileNotFoundError, FileExistsError, MemoryError) as exc:
        fail(str(exc))
        return
    levels = ", ".join("×".join(map(str, s)) for s in summary["levels"])
    print(f"{len(summary['levels'])} levels ({levels}) in {summary['seconds']:.1f} s")
    print(f"wrote {summary['out']}")


if __name__ == "__main__":
    main()
