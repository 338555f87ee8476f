"""What a campaign leaves in DIR besides the case folders: junit.xml, results.parquet/.csv, campaign.json."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from tools.campaign.paths import numeric_leaves
from tools.campaign.run import read_summary

VERDICTS = ("pass", "fail", "error")


def counts(records: list[dict]) -> dict[str, int]:
    """Cases per verdict, and ``host``: the errors the host spoiled (a real-time run that failed
    while the host stalled past the supervision's budget or made a TPDO late that the modelled bus
    had on time)."""
    out = {v: sum(1 for r in records if r["verdict"] == v) for v in VERDICTS}
    out["host"] = sum(1 for r in records if r.get("error_kind") == "host")
    return out


def exit_status(records: list[dict], searches: list[dict] = ()) -> int:
    """0 every case passed, 1 any failed, 2 any could not run (error)."""
    c = counts(records)
    if c["error"] or any(s.get("error") for s in searches):
        return 2
    return 1 if c["fail"] or any(s.get("failed") for s in searches) else 0


def write_junit(path: Path, name: str, records: list[dict], searches: list[dict], wall_s: float,
                dut: str = "") -> None:
    """One testsuite named after the campaign, one testcase per case; parameters as properties;
    ``dut``: the device under test's command, a property of the suite (none: the built-in firmware)."""
    c = counts(records)
    s_fail = sum(1 for s in searches if s.get("failed"))
    s_err = sum(1 for s in searches if s.get("error"))
    n = len(records) + len(searches)
    root = ET.Element("testsuites", name=name, tests=str(n), failures=str(c["fail"] + s_fail),
                      errors=str(c["error"] + s_err), time=f"{wall_s:.3f}")
    suite = ET.SubElement(root, "testsuite", name=name, tests=str(n), failures=str(c["fail"] + s_fail),
                          errors=str(c["error"] + s_err), skipped="0", time=f"{wall_s:.3f}")
    ET.SubElement(ET.SubElement(suite, "properties"), "property", name="dut", value=dut or "built-in firmware")
    for r in records:
        tc = ET.SubElement(suite, "testcase", classname=name, name=r["name"], time=f"{r['run'].get('wall_s', 0):.3f}")
        props = ET.SubElement(tc, "properties")
        for key, value in [("case_id", r["case_id"]), ("seed", r["seed"]), ("expect", r["expect"]),
                           *sorted(r["params"].items())]:
            ET.SubElement(props, "property", name=str(key), value=str(value))
        if r["verdict"] == "fail":
            ET.SubElement(tc, "failure", message=r["message"], type="criterion").text = r["message"]
        elif r["verdict"] == "error":
            ET.SubElement(tc, "error", message=r["message"],
                          type="host" if r.get("error_kind") == "host" else "case-error").text = r.get("log_tail", "")
        ET.SubElement(tc, "system-out").text = f"cases/{r['case_id']}/"
    for s in searches:
        tc = ET.SubElement(suite, "testcase", classname=name, name=f"search {s['key']} ({s['find']})",
                           time=f"{s.get('wall_s', 0):.3f}")
        props = ET.SubElement(tc, "properties")
        for key in ("key", "find", "value", "bracket", "probes"):
            ET.SubElement(props, "property", name=key, value=json.dumps(s.get(key)))
        if s.get("error"):
            ET.SubElement(tc, "error", message=s["message"], type="case-error").text = s["message"]
        elif s.get("failed"):
            ET.SubElement(tc, "failure", message=s["message"], type="search").text = s["message"]
        ET.SubElement(tc, "system-out").text = s["message"]
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def result_rows(records: list[dict], cases_dir: Path) -> list[dict]:
    """One row per case: identity, parameters (``param.KEY``), verdict, and the summary's numbers."""
    rows = []
    for r in records:
        row = {"case_id": r["case_id"], "name": r["name"], "kind": r["kind"], "seed": r["seed"],
               "expect": r["expect"], "verdict": r["verdict"], "message": r["message"],
               "wall_s": r["run"].get("wall_s"), "exit_status": r["run"].get("exit_status")}
        row.update({f"param.{k}": v for k, v in r["params"].items()})
        s = read_summary(cases_dir / r["case_id"]) or {}
        for section in ("metrics", "timing"):
            row.update({f"{section}.{k}": v for k, v in numeric_leaves(s.get(section, {})).items()})
        rows.append(row)
    return rows


def write_tables(out: Path, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    data = {}
    for col in columns:
        values = [row.get(col) for row in rows]
        kinds = {type(v) for v in values if v is not None}
        if len(kinds) > 1 and not kinds <= {int, float}:
            values = [None if v is None else str(v) for v in values]  # a parameter axis of mixed types
        elif kinds == {int, float}:
            values = [None if v is None else float(v) for v in values]
        data[col] = values
    table = pa.table(data) if rows else pa.table({"case_id": pa.array([], pa.string())})
    pq.write_table(table, out / "results.parquet")
    pacsv.write_csv(table, out / "results.csv")


def write_json(out: Path, doc: dict) -> None:
    (out / "campaign.json").write_text(json.dumps(doc, indent=2, default=str), encoding="utf-8")
