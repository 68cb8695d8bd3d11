"""Malformed plan, scenario and mapping documents, hypothesis-generated: a clear error, never a crash."""

from __future__ import annotations

import copy
import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from support import PAPER_MIN_SERVING, synthetic_mapping
from uav_twin.missions.plan import make_plan, plan_from_dict
from uav_twin.twin.model.errors import PlanError, ScenarioError
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.scenario import Scenario

S = Scenario()
MAP = synthetic_mapping(PAPER_MIN_SERVING, 4)
PLAN = make_plan(S.override(**{"fleet.n_uavs": 4}), MAP, [[0, 0, 2, 1]] * 24, {}).to_dict()

json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
json_any = st.recursive(
    json_leaf,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(doc, prefix=()):
    """Every (path) into a JSON document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            yield from _paths(v, (*prefix, i))


PLAN_PATHS = [p for p in _paths(PLAN) if p]


def _one_line(err: Exception) -> None:
    msg = str(err)
    assert msg and "\n" not in msg and len(msg) < 1000


@given(doc=json_any)
@settings(max_examples=150, deadline=None)
def test_random_documents_are_refused_cleanly(doc):
    for loader, exc in ((plan_from_dict, PlanError), (ServiceMap.from_dict, PlanError)):
        try:
            loader(doc)
        except exc as err:
            _one_line(err)
    try:
        Scenario.from_dict(doc)
    except ScenarioError as err:
        _one_line(err)


@given(path=st.sampled_from(PLAN_PATHS), value=json_any, drop=st.booleans())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mutated_plans_load_or_fail_with_one_line(path, value, drop):
    doc = copy.deepcopy(PLAN)
    node = doc
    for key in path[:-1]:
        node = node[key]
    if drop and isinstance(node, dict):
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value
    try:
        plan = plan_from_dict(json.loads(json.dumps(doc)))
    except PlanError as err:
        _one_line(err)
        return
    # Whatever loads must be a usable plan: it evaluates to finite numbers.
    import math

    assert math.isfinite(plan.evaluate().objective)
