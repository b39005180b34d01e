"""Time onnxruntime on a drogue ONNX export, one thread, batch 1 (used by `drogue bench`).

    python3 benches/onnxruntime_bench.py MODEL.onnx RUNS

Prints {"median_s": …, "runs": …} as JSON; exits non-zero with a one-line reason when
onnxruntime (pip install onnxruntime numpy) is not installed.
"""

import json
import sys
import time

try:
    import numpy as np
    import onnxruntime as ort
except ImportError as e:
    sys.exit(f"onnxruntime not installed ({e.name}): pip install onnxruntime numpy")


def main():
    path, runs = sys.argv[1], int(sys.argv[2])
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    shape = session.get_inputs()[0].shape
    side = int(shape[2])
    image = np.random.default_rng(0).random((1, 1, side, side), dtype=np.float32)
    feed = {session.get_inputs()[0].name: image}
    for _ in range(max(runs // 10, 1)):
        session.run(None, feed)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        session.run(None, feed)
        times.append(time.perf_counter() - start)
    times.sort()
    print(json.dumps({"median_s": times[len(times) // 2], "runs": runs}))


if __name__ == "__main__":
    main()
