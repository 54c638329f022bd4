"""closed-loop with module:Class planners: --policies, --policy-arg and their errors."""

import sys
import textwrap

import pytest

from decide import Abstain, BankSource, CostConfig
from scenarios.cli import main
from scenarios.closed_loop import POLICIES, compare
from scenarios.policies import parse_policies, parse_policy_args
from tests.decide.banks import synthetic_bank

SPEC = "examples.my_planner:MyPlanner"
ALWAYS = "tests.scenarios.test_cli_plugins:AlwaysAbstain"


class AlwaysAbstain:
    """A plug-in that hands every object over."""

    def reset(self) -> None:
        pass

    def decide(self, belief, probes_used):
        return Abstain()


def test_all_expands_to_the_built_in_comparison_beside_plug_ins():
    assert parse_policies("all", POLICIES) == POLICIES
    assert parse_policies(f" single-shot , {SPEC}", POLICIES) == ("single-shot", SPEC)
    assert parse_policies(f"all,{SPEC}", POLICIES) == (*POLICIES, SPEC)


def test_policy_args_are_typed_by_json():
    items = [f"{SPEC}.a=3", f"{SPEC}.b=0.5", f"{SPEC}.c=true", f"{SPEC}.d=null", f'{SPEC}.e="x=y"', f"{SPEC}.f=[1, 2]"]
    assert parse_policy_args(items, (SPEC,)) == {
        SPEC: {"a": 3, "b": 0.5, "c": True, "d": None, "e": "x=y", "f": [1, 2]}
    }
    # dots after the colon walk attributes: the key is what follows the last one
    assert parse_policy_args(["m:Outer.Inner.k=1"], ("m:Outer.Inner",)) == {"m:Outer.Inner": {"k": 1}}


@pytest.mark.parametrize(
    ("policies", "args", "message"),
    [
        ("single-shot,nosuch_module_zz:Planner", [], "cannot import module 'nosuch_module_zz'"),
        (f"single-shot,{SPEC}x", [], "'examples.my_planner' has no attribute 'MyPlannerx'"),
        ("single-shot,thresh", [], "unknown policies ['thresh']; expected any of ['single-shot',"),
        (
            "single-shot,collections:OrderedDict",
            [],
            "'collections:OrderedDict' builds a OrderedDict without a decide()",
        ),
        ("single-shot,,threshold", [], "an empty entry"),
        ("single-shot,single-shot", [], "'single-shot' is listed twice"),
        (SPEC, [f"{SPEC}=3"], f"--policy-arg '{SPEC}=3': expected module:Class.key=JSON"),
        (SPEC, [f"{SPEC}.max_probes"], f"--policy-arg '{SPEC}.max_probes': expected module:Class.key=JSON"),
        (SPEC, [f"{SPEC}.max-probes=3"], "expected module:Class.key=JSON"),
        (SPEC, [f"{SPEC}.name=abc"], "the value 'abc' is not JSON"),
        (SPEC, ["other.mod:Planner.k=1"], "policy 'other.mod:Planner' is not in --policies"),
        (f"threshold,{SPEC}", ["threshold.min_success=0.9"], "the built-in 'threshold' is built by the comparison"),
        (SPEC, [f"{SPEC}.max_probes=2", f"{SPEC}.max_probes=3"], f"'{SPEC}' already has max_probes=2"),
        (SPEC, [f"{SPEC}.max_rel_std=-1"], "max_rel_std must be a finite number > 0, got -1"),
        (SPEC, [f"{SPEC}.bogus=1"], "(built with bogus=1): TypeError: MyPlanner.__init__() got an unexpected keyword"),
    ],
)
def test_a_bad_plug_in_is_one_line_naming_it_and_exit_2(tmp_path, capsys, policies, args, message):
    argv = ["closed-loop", "--policies", policies, *(a for arg in args for a in ("--policy-arg", arg))]
    assert main([*argv, "--bootstrap", "20", "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before any bank is read
    (line,) = captured.err.splitlines()
    assert line.startswith("grasp-belief closed-loop: error: ") and message in line
    assert not list(tmp_path.iterdir())


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A user's planner module in an otherwise empty current folder (not on the import path)."""
    name = "user_planner_in_cwd"
    (tmp_path / f"{name}.py").write_text(
        textwrap.dedent(
            """
            from decide import Grip, grip_rule

            class Grips:
                def __init__(self, window=2.25):
                    self.window = window

                def reset(self):
                    pass

                def decide(self, belief, probes_used):
                    return Grip(grip_rule(belief).depth_m)
            """
        )
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    yield name
    sys.modules.pop(name, None)


def test_a_module_in_the_current_folder_imports_as_a_user_expects(user_module, tmp_path, capsys):
    path_before = list(sys.path)
    argv = ["closed-loop", "--policies", f"single-shot,{user_module}:Grips", "--bootstrap", "20", "--orders", "1"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 0
    assert sys.path == path_before  # the current folder was on the import path for the import only
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines() if line.startswith("  ")}
    # a planner that grips at once is single-shot by another name
    assert rows[f"{user_module}:Grips"] == rows["single-shot"]


def test_a_plug_in_that_abstains_is_recosted_at_every_cost_of_abstaining():
    bank = BankSource(synthetic_bank(n=30, probes=3, rho=0.0, seed=3))
    costs = CostConfig(c_abstain=0.3)
    result = compare(bank, bank, policies=("threshold", ALWAYS), n_boot=0, costs=costs, abstain_costs=(0.1, 0.3, 0.5))
    assert result["policies"][ALWAYS]["abstain"]["value"] == 1.0
    assert result["policy_args"] == {ALWAYS: {}}
    for row in result["abstain_sweep"]:
        threshold = row["policies"]["threshold"]["expected_cost"]["value"]
        # the paired difference is taken against the plug-in's cost at this c_abstain (one probe plus the hand-over)
        plug_in = costs.c_probe + row["c_abstain"]
        assert row["versus"]["threshold"][ALWAYS]["value"] == pytest.approx(threshold - plug_in)


def test_compare_refuses_arguments_for_a_policy_it_does_not_run():
    bank = BankSource(synthetic_bank(n=10, probes=2, seed=5))
    with pytest.raises(ValueError, match="only the module:Class policies compared take them"):
        compare(bank, bank, policies=("single-shot",), policy_args={SPEC: {"max_probes": 2}}, n_boot=0)
