"""The leave-one-out split and the statistics of scripts/latent_cv.py:
each demo is held out once, with every other demo's rows, in order, in
its training CSV; the standard error is the sample one."""

import csv
import math
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import latent_cv  # noqa: E402


def rows(path):
    with open(path) as f:
        return list(csv.reader(f))


def test_each_demo_is_held_out_once_and_the_rest_train(tmp_path):
    data = tmp_path / "set.csv"
    header = ["demo", "t", "x1", "x2", "x3"]
    body = [[f"d{k}", f"{i * 0.1:.1f}", str(k), str(i), str(k * i)] for k in (0, 1, 2) for i in range(4)]
    with open(data, "w", newline="") as f:
        csv.writer(f).writerows([header] + body)
    folds = latent_cv.folds(data, tmp_path)
    assert [name for name, _, _ in folds] == ["d0", "d1", "d2"]
    for name, train, held in folds:
        t, h = rows(train), rows(held)
        assert t[0] == header and h[0] == header
        assert h[1:] == [r for r in body if r[0] == name]
        assert t[1:] == [r for r in body if r[0] != name]


def test_the_standard_error_is_the_sample_deviation_over_root_n():
    xs = [0.3, -1.2, 0.5, 2.0, -0.1]
    m, se = latent_cv.mean_se(xs)
    assert math.isclose(m, statistics.mean(xs))
    assert math.isclose(se, statistics.stdev(xs) / math.sqrt(len(xs)))
    assert math.isnan(latent_cv.mean_se([1.0])[1])


def test_each_model_gets_its_own_flags_and_both_the_epochs():
    assert latent_cv.models(2, None, None, None) == [("direct", []), ("latent", ["--latent", "2"])]
    assert latent_cv.models(3, "--latent 2 --manifold-term data", "--augment-sigma 1.5", 120) == [
        ("direct", ["--augment-sigma", "1.5", "--epochs", "120"]),
        ("latent", ["--latent", "2", "--manifold-term", "data", "--epochs", "120"]),
    ]
