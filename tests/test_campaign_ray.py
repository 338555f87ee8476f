"""The Ray executor on a two-node Ray cluster on this machine (``ray.cluster_utils.Cluster``).

Each node offers one CPU and each case asks for one, so two cases run side by side only by landing
on both nodes; the files each task returned must be in the campaign's case folders and judged.
Skipped only where Ray is not installed (``pip install -e '.[ray]'``; CI installs it).
"""

from __future__ import annotations

import json
import os
import tomllib

import pytest

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

from tools.campaign.commands import run_campaign  # noqa: E402
from tools.campaign.file import parse_campaign  # noqa: E402

CAMPAIGN = """
[campaign]
name = "ray-two-nodes"
duration = 0.25

[[axis]]
key = "firmware.max_torque_nm"
values = [3.0, 10.0]

[[criterion]]
metric = "metrics.max_abs_torque_nm"
max = 5.0
"""


@pytest.fixture(scope="module")
def cluster():
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c
    c.shutdown()


def test_cases_land_on_both_nodes_and_come_back(cluster, tmp_path):
    camp = parse_campaign(tomllib.loads(CAMPAIGN))
    ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
    try:
        nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
        doc = run_campaign(camp, tmp_path, executor="ray", progress=False, report=False)
    finally:
        ray.shutdown()
    assert len(nodes) == 2
    recs = doc["cases"]
    assert len(recs) == 2
    used = {r["run"]["node_id"] for r in recs}
    assert used == nodes  # SPREAD over two single-CPU nodes
    if os.geteuid() == 0:  # Ray's workers run at niceness 15; a case runs at the driver's (lowering needs root)
        assert [r["run"]["nice"] for r in recs] == [os.nice(0)] * 2
    # the torque limit decides the verdict (3 N·m bounds max|τ| below 5; 10 does not)
    assert {r["params"]["firmware.max_torque_nm"]: r["verdict"] for r in recs} == {3.0: "pass", 10.0: "fail"}
    for r in recs:
        case = tmp_path / "cases" / r["case_id"]
        assert (case / "run.mcap").stat().st_size > 0
        summary = json.loads((case / "summary.json").read_text())
        assert summary["firmware"]["exit_status"] == 0
    assert (tmp_path / "junit.xml").exists() and (tmp_path / "results.parquet").exists()
