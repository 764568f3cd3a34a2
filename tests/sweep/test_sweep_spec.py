"""The sweep spec: every bad input named before any task runs; grids, draws, hash, batches."""

import tomllib

import pytest

from experiments.sweep.spec import (
    AXES,
    SPECS_DIR,
    SpecError,
    batches,
    builtin_spec_path,
    expand,
    parse_spec,
    to_toml,
)

BASE = """
name = "t"
stages = ["generate", "identify"]
[grid]
seed = { range = [0, 3] }
torque_noise = [0.005, 0.02]
[generate]
source = "exact"
"""


RIG = """
name = "r"
stages = ["generate", "identify", "compare"]
[grid]
seed = { range = [0, 3] }
"""


def test_new_options_at_their_default_leave_the_hash_alone():
    """[generate] vmap and [compare] draws came later: unnamed or at their default, the
    normalised spec (and so the hash of every older spec) is what it was."""
    plain = parse_spec(RIG)
    assert parse_spec(RIG + "[generate]\nvmap = false\n[compare]\ndraws = 0\n").hash == (
        plain.hash)
    assert "vmap" not in plain.generate and "draws" not in plain.compare
    assert parse_spec(RIG + "[compare]\ndraws = 3\n").compare["draws"] == 3
    vm = parse_spec(RIG + "[generate]\nvmap = true\n[run]\nbatch = 2\n")
    assert vm.generate["vmap"] is True and vm.hash != plain.hash


def _bad(text, *words):
    with pytest.raises(SpecError) as err:
        parse_spec(text, "spec.toml")
    msg = str(err.value)
    assert msg.startswith("spec.toml: ")
    for w in words:
        assert w in msg, msg
    return msg


def test_points_are_the_product_with_seed_innermost():
    spec = parse_spec(BASE)
    pts = expand(spec)
    assert [(p.axes["torque_noise"], p.axes["seed"]) for p in pts] == [
        (0.005, 0), (0.005, 1), (0.005, 2), (0.02, 0), (0.02, 1), (0.02, 2)]
    assert [p.index for p in pts] == list(range(6))
    assert len({p.key for p in pts}) == 6
    assert set(pts[0].axes) == set(AXES)


def test_batches_group_seeds_of_one_configuration_only():
    spec = parse_spec(BASE.replace('source = "exact"', 'source = "exact"\n[run]\nbatch = 2'))
    tasks = batches(spec, expand(spec))
    # 3 seeds per noise level in batches of 2: [0, 1], [2] per level, never across levels
    assert [[p.index for p in t.points] for t in tasks] == [[0, 1], [2], [3, 4], [5]]


def test_hash_ignores_layout_and_description_not_values():
    a = parse_spec(BASE)
    b = parse_spec("# a comment\n" + BASE.replace('name = "t"', 'name = "t"\ndescription = "x"'))
    c = parse_spec(BASE.replace("0.02]", "0.03]"))
    assert a.hash == b.hash
    assert a.hash != c.hash
    assert [p.key for p in expand(a)] == [p.key for p in expand(b)]


def test_to_toml_round_trips():
    d = tomllib.loads(BASE)
    assert parse_spec(to_toml(d)).hash == parse_spec(BASE).hash


def test_value_forms_and_random_draws_are_reproducible():
    text = BASE.replace("torque_noise = [0.005, 0.02]",
                        'torque_noise = { draw = "loguniform", low = 1e-3, high = 1e-1, n = 4, '
                        "seed = 7 }")
    a, b = expand(parse_spec(text)), expand(parse_spec(text))
    vals = sorted({p.axes["torque_noise"] for p in a})
    assert vals == sorted({p.axes["torque_noise"] for p in b})
    assert len(vals) == 4 and all(1e-3 <= v <= 1e-1 for v in vals)
    g = parse_spec(BASE.replace("[0.005, 0.02]", "{ logspace = [0.001, 0.1, 3] }")).grids[0]
    # geomspace of three points spans two decades: 1e-3, 1e-2, 1e-1 up to rounding
    assert g["torque_noise"] == pytest.approx([1e-3, 1e-2, 1e-1], rel=1e-12)
    s = parse_spec(BASE.replace("{ range = [0, 3] }",
                                '{ draw = "integers", low = 0, high = 1000, n = 5 }'))
    assert len(set(s.grids[0]["seed"])) == 5


def test_several_grids_are_a_union_and_may_not_overlap():
    text = BASE.replace("[grid]", "[[grid]]") + '[[grid]]\nmethod = ["adam"]\nseed = [0]\n'
    pts = expand(parse_spec(text))
    assert len(pts) == 7 and pts[-1].axes["method"] == "adam"
    dup = BASE.replace("[grid]", "[[grid]]") + "[[grid]]\nseed = [1]\ntorque_noise = [0.02]\n"
    with pytest.raises(SpecError, match="appears twice"):
        expand(parse_spec(dup))


@pytest.mark.parametrize("text, words", [
    (BASE.replace("[grid]", "[grid]\nnoise = [1]"), ("unknown axis 'noise'", "torque_noise")),
    (BASE.replace('stages = ["generate", "identify"]', 'stages = ["generate", "fit"]'),
     ("unknown stage 'fit'",)),
    (BASE.replace('stages = ["generate", "identify"]', 'stages = ["identify"]'),
     ("not a prefix",)),
    (BASE.replace("[0.005, 0.02]", "[]"), ("empty grid", "torque_noise")),
    (BASE.replace("{ range = [0, 3] }", "{ range = [3, 3] }"), ("empty grid", "seed")),
    ('name = "t"\n[grid]\n', ("empty grid",)),
    ('name = "t"\n', ("no [grid]",)),
    (BASE + "[identify]\ncutof_hz = 5\n", ("[identify]", "unknown key 'cutof_hz'")),
    (BASE + "colour = 1\n", ("unknown key 'colour'",)),
    (BASE.replace("[0.005, 0.02]", "[-1.0]"), ("torque_noise", ">= 0")),
    (BASE.replace("[grid]", '[grid]\nmethod = ["sgd"]'), ("method", "wls")),
    (BASE.replace("[grid]", '[grid]\nfriction_law = ["lugre"]'), ("friction_law",
                                                                  "no effect")),
    (BASE.replace("[grid]", '[grid]\ncontroller = ["plain-pd"]'), ("compare",)),
    (BASE.replace("[0.005, 0.02]", "[0.005, 0.005]"), ("repeated",)),
    (BASE + "[run]\nbatch = 0\n", ("[run] batch", ">= 1")),
    (BASE + "[outputs]\nkeep = [\"logs\"]\n", ("[outputs] keep",)),
    ("stages = [\n", ("not valid TOML",)),
    (BASE.replace('source = "exact"', 'source = "exact"\nvmap = true') + "[run]\nbatch = 2\n",
     ("[generate] vmap", "only with source = 'rig'")),
    (RIG + "[generate]\nvmap = true\n", ("[generate] vmap", "[run] batch >= 2")),
    (RIG + "[generate]\nvmap = 1\n[run]\nbatch = 2\n", ("[generate] vmap", "true or false")),
    (RIG + "[compare]\ndraws = -1\n", ("[compare] draws", ">= 0")),
    (RIG + "[compare]\ndraws = 2.5\n", ("[compare] draws", "integer")),
    (RIG + "[compare]\ndraws = 20000\n", ("[compare] draws", "<= 10000")),
    (RIG.replace('"compare"]', ']').replace(', ]', ']') + "[compare]\ndraws = 5\n",
     ("[compare] draws = 5", "needs the 'compare' stage")),
])
def test_bad_specs_are_named(text, words):
    _bad(text, *words)


def test_builtin_specs_parse():
    names = sorted(p.stem for p in SPECS_DIR.glob("*.toml"))
    assert {"identification", "rig_identification"} <= set(names)
    for n in names:
        spec = parse_spec(builtin_spec_path(n).read_text(), n)
        assert expand(spec)
    with pytest.raises(FileNotFoundError, match="identification"):
        builtin_spec_path("nope")


def test_the_studies_run_the_shipped_specs():
    """With their defaults the studies' sweeps are the shipped specs (same hash, same table)."""
    from experiments.studies import identification, rig_identification

    for mod, name in ((identification, "identification"),
                      (rig_identification, "rig_identification")):
        shipped = parse_spec(builtin_spec_path(name).read_text(), name)
        assert parse_spec(mod.study_spec(), name).hash == shipped.hash
    small = parse_spec(identification.study_spec(seeds=6, adam_seeds=0), "s")
    assert len(expand(small)) == 12 and small.run["batch"] == 6
