"""Memory of the core: forest node memory, frame store, and the DDR bandwidth."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ['PAPER_FOREST_BYTES', 'memory']


#: The paper's estimate of the forest's memory (Section 2.3): 85 kB.
PAPER_FOREST_BYTES = 85_000


def memory(cfg, model, width: int, height: int, fps: float, out: Path) -> dict:
    """Forest node memory (used and allocated bytes; ``forest.json`` of
    :func:`~tauflow.model.nodemem.write_image` in ``out/forest``), frame-store bytes
    on chip and in DDR, and the DDR bandwidth at ``fps``."""
    from tauflow.model.nodemem import memory_depth, node_word_bits, write_image

    from tauflow.rtl.ddr_history import DdrHistory
    from tauflow.rtl.frame_history import FrameHistory
    folder = write_image(model.qforest, out / "forest")
    meta = json.loads((folder / "forest.json").read_text())
    bits = node_word_bits(cfg)
    rd, wr = DdrHistory.bytes_per_pixel(cfg)
    px = width * height
    return {
        "forest_trees": cfg.n_trees, "forest_nodes": int(sum(meta["n_nodes"])),
        "node_word_bits": bits, "forest_used_bytes": meta["bytes"],
        "forest_allocated_bytes": cfg.n_trees * memory_depth(cfg) * bits / 8,
        "forest_words_per_tree": memory_depth(cfg), "paper_forest_bytes": PAPER_FOREST_BYTES,
        "frame_store_onchip_bytes": FrameHistory.memory_bits(cfg=cfg, width=width,
                                                             height=height) / 8,
        "frame_store_ddr_bytes": DdrHistory.memory_bytes(cfg=cfg, width=width, height=height),
        "ddr_bytes_per_pixel": {"read": rd, "write": wr},
        "ddr_fps": fps, "ddr_bandwidth_bytes_s": (rd + wr) * px * fps,
    }
