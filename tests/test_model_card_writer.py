"""scripts/write_model_card.py: a policy's card names what its classifier came from (trained on from another
policy, averaged from several, taught by one) and holds the held-out figures it computed."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest

from theta_sim.cli import main

@pytest.fixture(scope="module")
def card_writer(load_script):
    return load_script("write_model_card")


def _card(card_writer, policy: Path, tiny_data: Path, tiny_policy: Path, tmp_path: Path) -> str:
    """The card of ``policy``, held out on tiny_data (its segmenter's records taken from tiny_policy, which
    trained it: a classifier-only run writes only the classifier's)."""
    if not (policy / "metrics-segmenter.json").is_file():
        shutil.copyfile(tiny_policy / "metrics-segmenter.json", policy / "metrics-segmenter.json")
    commands = tmp_path / "commands.sh"
    commands.write_text("theta-sim train ...\n")
    card_writer.write_card(argparse.Namespace(policy=policy, heldout=[f"tiny={tiny_data}"], commands=commands,
                                              notes=None, history="docs/history.md"))
    return (policy / "MODEL_CARD.md").read_text()


def test_a_card_names_the_policy_trained_on_from_and_its_held_out_figures(card_writer, lineage, tiny_data,
                                                                          tiny_policy, tmp_path):
    child = tmp_path / "child"
    shutil.copytree(lineage[1], child)
    card = _card(card_writer, child, tiny_data, tiny_policy, tmp_path)
    assert "trained on from the classifier of the policy parent" in card
    figures = json.loads((child / "policy.json").read_text())["card"]["tiny"]
    rows = len((tiny_data / "labels.csv").read_text().splitlines()) - 1
    assert f"| tiny (seed 3, {rows} samples) | {figures['accuracy']:.4f} |" in card and figures["n_samples"] == rows
    assert (child / "confusion-tiny.png").is_file()


def test_a_card_names_the_classifiers_averaged_and_the_teacher(card_writer, lineage, tiny_data, tiny_policy,
                                                               tmp_path):
    taught = tmp_path / "taught"
    shutil.copytree(lineage[1], taught)
    meta = json.loads((taught / "policy.json").read_text())
    meta["name"] = "taught"
    meta["classifier"].update(taught_by="pair", distill=0.5)  # as train --teacher pair --distill 0.5 records it
    (taught / "policy.json").write_text(json.dumps(meta))
    card = _card(card_writer, taught, tiny_data, tiny_policy, tmp_path)
    assert "learned in part from the classifier of the policy pair (distillation: a share\n0.5 of its bin loss" in card

    soup = tmp_path / "soup"
    assert main(["ensemble", "--average-weights", str(taught), str(lineage[0]), "--out", str(soup)]) == 0
    card = _card(card_writer, soup, tiny_data, tiny_policy, tmp_path)
    assert "element-wise mean of 2 classifiers' (taught; parent)" in card
    # each member's lineage, and no distillation claimed for the average itself: only its first member was taught
    assert ("mean (`theta-sim ensemble --average-weights`) of those of\ntaught, trained on from the policy parent, "
            "taught by the policy pair;\nparent, trained on from the policy tiny\n") in card
    assert "learned in part" not in card

    # an average of an average says what the inner one was made of
    nested = tmp_path / "nested"
    assert main(["ensemble", "--average-weights", str(soup), str(lineage[1]), "--out", str(nested)]) == 0
    card = _card(card_writer, nested, tiny_data, tiny_policy, tmp_path)
    assert "of those of\nsoup, itself the mean of the weights of taught, parent;\nchild, trained on from" in card


def test_an_ensemble_card_names_its_members_lineage_as_an_average_does(card_writer, lineage, tiny_data, tiny_policy,
                                                                       tmp_path):
    pair = tmp_path / "pair"
    assert main(["ensemble", str(lineage[1]), str(lineage[0]), "--out", str(pair)]) == 0
    card = _card(card_writer, pair, tiny_data, tiny_policy, tmp_path)
    assert "the mean of 2 MobileNetV2" in card and "classifiers' bin logits (child; parent)" in card
    assert ("is an ensemble (`theta-sim ensemble`) of\nchild, trained on from the policy parent;\n"
            "parent, trained on from the policy tiny\n") in card
    # the curves and the wall time are the first member's, said so on the card
    assert "of its first member, child, going on from the policy parent" in card
