"""bus.object_dictionary.load_od's cache of parsed EDS files: what it returns is what canopen's
own parse of the same file returns, and a changed EDS is never answered from the cache."""

from __future__ import annotations

import canopen
import pytest

from bus.object_dictionary import EDS_PATH, PRODUCER_HEARTBEAT, load_od, od_cache_dir


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("WMR_HIL_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "od"


def _same(a, b, path: str = "od", seen: set | None = None) -> None:
    """Recursive equality of two object graphs: types, values and every instance attribute."""
    seen = set() if seen is None else seen
    if id(a) in seen:
        return
    seen.add(id(a))
    assert type(a) is type(b), path
    if isinstance(a, (int, float, str, bytes, bool, type(None), set, frozenset)):
        assert a == b, path
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]", seen)
    elif isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            _same(a[k], b[k], f"{path}[{k!r}]", seen)
    else:
        _same(vars(a), vars(b), f"{path}.__dict__", seen)


@pytest.mark.parametrize("node_id", [1, 2, 127])
def test_a_cached_dictionary_is_canopens_own_parse(node_id, cache_dir):
    parsed = canopen.import_od(str(EDS_PATH), node_id)
    first = load_od(node_id)
    assert len(list(cache_dir.glob("*.pickle"))) == 1  # the parse was kept
    second = load_od(node_id)  # from the cache
    _same(parsed, first)
    _same(parsed, second)
    assert second is not load_od(node_id)  # a fresh object each call: a node's writes stay its own
    assert second[0x1400][1].default == 0x200 + node_id  # $NODEID substituted for this node


def test_a_changed_eds_is_parsed_again(tmp_path, cache_dir):
    eds = tmp_path / "drive.eds"
    text = EDS_PATH.read_text()
    eds.write_text(text)
    assert load_od(1, eds)[PRODUCER_HEARTBEAT].default == 100
    eds.write_text(text.replace("ParameterName=Producer heartbeat time\nObjectType=0x7\nDataType=0x0006\n"
                                "AccessType=rw\nDefaultValue=100", "ParameterName=Producer heartbeat time\n"
                                "ObjectType=0x7\nDataType=0x0006\nAccessType=rw\nDefaultValue=250"))
    assert load_od(1, eds)[PRODUCER_HEARTBEAT].default == 250
    assert len(list(cache_dir.glob("*.pickle"))) == 2


def test_a_damaged_cache_entry_is_parsed_again(cache_dir):
    load_od(1)
    (entry,) = cache_dir.glob("*.pickle")
    entry.write_bytes(b"not a pickle")
    _same(canopen.import_od(str(EDS_PATH), 1), load_od(1))
    _same(canopen.import_od(str(EDS_PATH), 1), load_od(1))  # and the entry was written anew


def test_an_unwritable_cache_dir_is_bypassed(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("WMR_HIL_CACHE_DIR", str(blocker))  # a file: no directory can be made under it
    assert od_cache_dir().parent == blocker
    _same(canopen.import_od(str(EDS_PATH), 2), load_od(2))
