"""tests/longest_first.py: the suite's files longest first, each file's tests as collected."""
from __future__ import annotations

import json

from tests.longest_first import FileSeconds, load_table, order


class Item:
    def __init__(self, nodeid: str, *marks: str):
        self.nodeid, self.marks = nodeid, marks

    def get_closest_marker(self, name):
        return name if name in self.marks else None


def ids(items):
    return [i.nodeid for i in items]


def test_files_go_longest_first_and_keep_their_tests_in_order():
    items = [Item("a.py::t1"), Item("b.py::t1"), Item("a.py::t2"), Item("c.py::t1"),
             Item("b.py::t2")]
    table = {"a.py": 3.0, "b.py": 160.0, "c.py": 40.0}
    assert ids(order(items, table)) == ["b.py::t1", "b.py::t2", "c.py::t1", "a.py::t1",
                                        "a.py::t2"]


def test_an_unlisted_file_counts_by_its_markers():
    # new.py: one slow test (10 s) and two unmarked (0.05 s each) = 10.1 s, between 40 and 3
    items = [Item("a.py::t"), Item("new.py::fast1"), Item("new.py::long", "slow"),
             Item("new.py::fast2"), Item("c.py::t")]
    table = {"a.py": 3.0, "c.py": 40.0}
    assert ids(order(items, table)) == ["c.py::t", "new.py::fast1", "new.py::long",
                                        "new.py::fast2", "a.py::t"]


def test_equal_lengths_order_by_name_so_every_worker_collects_the_same_order():
    items = [Item("z.py::t"), Item("m.py::t"), Item("a.py::t")]
    assert ids(order(items, {})) == ["a.py::t", "m.py::t", "z.py::t"]


class Report:
    def __init__(self, nodeid, duration):
        self.nodeid, self.duration = nodeid, duration


def test_recorded_seconds_sum_each_files_phases_and_load_back(tmp_path):
    path = tmp_path / "seconds.json"
    rec = FileSeconds(str(path))
    for nodeid, d in (("a.py::t1", 1.25), ("a.py::t1", 0.5), ("b.py::t", 2.0),
                      ("a.py::t2", 0.3)):
        rec.add(Report(nodeid, d))
    rec.write()
    assert json.loads(path.read_text()) == {"a.py": 2.0, "b.py": 2.0}
    assert load_table(str(path)) == {"a.py": 2.0, "b.py": 2.0}


def test_a_missing_or_broken_table_orders_by_markers_alone(tmp_path):
    assert load_table(str(tmp_path / "none.json")) == {}
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert load_table(str(bad)) == {}
    bad.write_text("[1, 2]")                       # JSON, but not a table
    assert load_table(str(bad)) == {}
