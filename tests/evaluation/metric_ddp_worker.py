"""Two CPU processes (gloo) each update the metrics of ``metric_cases`` with half the batches.

Usage: python metric_ddp_worker.py OUT_JSON

Rank ``r`` takes the batches ``metric_cases.RANK_BATCHES[r]``; rank 1 holds only batches whose
masks are empty: no image inside M (an empty list state on that rank). After
``compute()`` (which gathers every state from both ranks) rank 0 writes the figures to OUT_JSON.
"""

import json
import os
import socket
import sys
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).parent))
import metric_cases


def _rank(rank: int, port: int, out: str) -> None:
    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    try:
        mine = metric_cases.RANK_BATCHES[rank]
        figures = metric_cases.results(metric_cases.feed(metric_cases.metrics(), mine))
        if rank == 0:
            Path(out).write_text(json.dumps(figures))
    finally:
        dist.destroy_process_group()


def main() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_rank, args=(port, sys.argv[1]), nprocs=2, join=True)


if __name__ == "__main__":
    main()
