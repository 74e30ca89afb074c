"""One of two processes that train one PPO policy together (tests/test_learning.py
starts both): ``python distributed_ppo.py PORT PROCESS_ID``. Prints the SHA-1 of the
trained parameters, of the initial ones, and process 0's last evaluation."""

import hashlib
import json
import sys

from qpjax.envs import training

port, process_id = sys.argv[1], int(sys.argv[2])
training.initialize_distributed(f"localhost:{port}", num_processes=2, process_id=process_id)

import jax  # noqa: E402
import numpy as np  # noqa: E402


def digest(tree) -> str:
    return hashlib.sha1(b"".join(np.asarray(x).tobytes() for x in jax.tree.leaves(tree))).hexdigest()


record, params = training.train(
    "AUVStationKeepingWrench", "tiny", seed=0, env_kwargs={"episode_seconds": 0.2}, progress=False, with_params=True
)
print("PARAMS", digest(params))
print("DEVICES", jax.device_count(), jax.local_device_count())
print("CURVE", json.dumps(record["curve"]))
