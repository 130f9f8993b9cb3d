"""Execute ``notebooks/compare.ipynb`` headless and write it, with outputs, as HTML.

    python notebooks/run.py [NOTEBOOK] [--out DIR] [--timeout SECONDS]

(``make notebook``.)  Everything Jupyter writes stays under the output folder
(default ``build/notebook/``): ``JUPYTER_DATA_DIR`` (with the kernel spec ``tauflow``,
which starts this interpreter, i.e. the project's ``.venv``, and the kernels'
connection files), ``JUPYTER_CONFIG_DIR``, ``IPYTHONDIR`` and matplotlib's cache, so
nothing is read from or written to the home folder.  The kernel's working folder is the
repository root.

Writes ``<out>/<name>.ipynb`` (executed, outputs included; the notebook in ``notebooks/``
stays without outputs) and ``<out>/<name>.html``, also when a cell fails (up to the
failing cell).  Exit status 0 when every cell ran; otherwise one line on stderr,
``notebook: <name>: cell N (its first line) failed: <error>``
(N counts all cells from 1), and exit status 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "notebooks" / "compare.ipynb"
OUT = ROOT / "build" / "notebook"
KERNEL = "tauflow"


def jupyter_env(out: Path) -> dict[str, str]:
    """Point every Jupyter / IPython / matplotlib folder into ``out`` (set in
    ``os.environ`` before jupyter_core is imported, and inherited by the kernel)."""
    dirs = {
        "JUPYTER_DATA_DIR": out / "jupyter" / "data",
        "JUPYTER_RUNTIME_DIR": out / "jupyter" / "runtime",
        "JUPYTER_CONFIG_DIR": out / "jupyter" / "config",
        "IPYTHONDIR": out / "ipython",
        "MPLCONFIGDIR": out / "matplotlib",
    }
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    env = {k: str(v) for k, v in dirs.items()}
    env |= {
        # Only the folders above (no user-level or system-wide Jupyter paths), and the
        # platformdirs layout (no migration warning from jupyter_core).
        "JUPYTER_PLATFORM_DIRS": "1",
        "JUPYTER_PREFER_ENV_PATH": "1",
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
        "PYTHONHASHSEED": os.environ.get("PYTHONHASHSEED", "0"),
    }
    return env


def install_kernel(data_dir: Path) -> None:
    """Kernel spec ``tauflow``: this interpreter running ipykernel."""
    d = data_dir / "kernels" / KERNEL
    d.mkdir(parents=True, exist_ok=True)
    spec = {"argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "tauflow (.venv)", "language": "python",
            "metadata": {"debugger": False}}
    (d / "kernel.json").write_text(json.dumps(spec, indent=1) + "\n")


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _failure(nb, exc) -> str:
    """``cell N failed: Name: value`` from the executed notebook's first error output."""
    for i, cell in enumerate(nb.cells, start=1):
        for o in cell.get("outputs", []):
            if o.get("output_type") == "error":
                first = _one_line(next((ln for ln in cell.source.splitlines() if ln.strip()), ""), 40)
                return (f"cell {i} ({first}) failed: {o.get('ename', 'Error')}: "
                        f"{_one_line(o.get('evalue', ''))}")
    return f"{type(exc).__name__}: {_one_line(exc)}"


def write_html(nb, path: Path) -> None:
    from nbconvert import HTMLExporter
    body, _ = HTMLExporter().from_notebook_node(nb)
    path.write_text(body, encoding="utf-8")


def execute(notebook: Path = NOTEBOOK, out: Path = OUT, timeout: int = 900) -> int:
    out = Path(out).resolve()
    env = jupyter_env(out)
    os.environ.update(env)
    install_kernel(Path(env["JUPYTER_DATA_DIR"]))

    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    nb = nbformat.read(notebook, as_version=4)
    # The kernel's own log at ERROR only: its start-up warning about TCP without
    # encryption (the kernel listens on the loopback address only) is not ours to show.
    client = NotebookClient(nb, timeout=timeout, kernel_name=KERNEL, allow_errors=False,
                            record_timing=True, resources={"metadata": {"path": str(ROOT)}},
                            extra_arguments=["--IPKernelApp.log_level=ERROR"])
    t0 = time.monotonic()
    error = None
    try:
        client.execute()
    except (CellExecutionError, CellTimeoutError, DeadKernelError, RuntimeError) as e:
        error = _failure(nb, e)
    except KeyboardInterrupt:
        error = "interrupted"
    seconds = time.monotonic() - t0
    name = notebook.stem
    nbformat.write(nb, out / f"{name}.ipynb")
    write_html(nb, out / f"{name}.html")
    if error:
        print(f"notebook: {name}: {error}", file=sys.stderr)
        return 1
    print(f"notebook: {name}: executed in {seconds:.0f} s; {out / (name + '.html')}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("notebook", nargs="?", type=Path, default=NOTEBOOK)
    p.add_argument("--out", type=Path, default=OUT, help="output folder (default build/notebook)")
    p.add_argument("--timeout", type=int, default=900, help="seconds allowed per cell")
    a = p.parse_args(argv)
    if not a.notebook.exists():
        print(f"notebook: {a.notebook}: no such file", file=sys.stderr)
        return 2
    return execute(a.notebook.resolve(), a.out, a.timeout)


if __name__ == "__main__":
    sys.exit(main())
