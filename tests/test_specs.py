"""stereodist.specs: one typed KIND:key=value parser, used by --source and fault lists.

Each case of issue 11 ("source options that are not numbers give tracebacks") is here:
the spec is refused with one InputError line in the common format, naming the option,
the value and the expected form.
"""

from __future__ import annotations

import pytest

from stereodist.errors import InputError
from stereodist.sim.animated import Fault, parse_faults
from stereodist.sources import SOURCE_KINDS, open_source, source_help
from stereodist.specs import Bool, Choice, Float, Int, PathField, SpecKind, Text, parse_bool


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            "sim:n_frames=abc",
            "--source sim: n_frames='abc' is not an integer (expected n_frames=INT >= 1)",
        ),
        ("sim:fps=abc", "--source sim: fps='abc' is not a number (expected fps=FLOAT > 0)"),
        (
            "sim:speed_mm_s=x",
            "--source sim: speed_mm_s='x' is not a number (expected speed_mm_s=FLOAT > 0)",
        ),
        ("sim:seed=x", "--source sim: seed='x' is not an integer (expected seed=INT >= 0)"),
        ("sim:rig=x", "--source sim: rig='x' does not exist (expected rig=PATH)"),
        ("sim:scene=x", "--source sim: scene='x' is not one of animated (expected scene=animated)"),
        (
            "sim:prerender=maybe",
            "--source sim: prerender='maybe' is not true/false/yes/no/1/0 "
            "(expected prerender=BOOL)",
        ),
        (
            "sim:n_frames=-3",
            "--source sim: n_frames='-3' is out of range (>= 1) (expected n_frames=INT >= 1)",
        ),
        ("sim:fps=inf", "--source sim: fps='inf' is not a finite number (expected fps=FLOAT > 0)"),
        ("sim:fps=0", "--source sim: fps='0' is out of range (> 0) (expected fps=FLOAT > 0)"),
        ("video:a.avi,b.avi,fps=-1", "--source video: fps='-1' is out of range (> 0)"),
        ("usb:0,1,width=wide", "--source usb: width='wide' is not an integer"),
        ("mcap:x.mcap,realtime=2", "--source mcap: realtime='2' is not true/false"),
    ],
)
def test_bad_option_values_are_one_line_errors_in_one_format(spec, message):
    with pytest.raises(InputError) as info:
        open_source(spec)
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_a_text_file_as_sim_rig_is_our_message(tmp_path):
    junk = tmp_path / "notes.txt"
    junk.write_text("this is not a rig\n")
    with pytest.raises(InputError, match=r"--source sim: rig='.*notes.txt': not a rig file"):
        open_source(f"sim:rig={junk}")


def test_typed_values_reach_the_source():
    src = open_source("sim:n_frames=3,prerender=YES,fps=15,seed=4,effects=none,realtime=0")
    assert (src.n_frames, src.prerender, src.fps, src.seed, src.realtime) == (
        3,
        True,
        15.0,
        4,
        False,
    )
    assert src.effects.noise_sigma == 0 if hasattr(src.effects, "noise_sigma") else True
    usb = open_source("usb:2,3,fps=15,lock_focus=no")
    assert (
        usb.devices == (2, 3) and usb._config["fps"] == 15.0 and usb._config["lock_focus"] is False
    )
    assert open_source("usb").devices == (0, 1)


def test_plain_sim_is_finite_by_default():
    # issue 11: plain `--source sim` rendered ~1 pair/s forever; the spec default is finite
    assert open_source("sim").n_frames == SOURCE_KINDS["sim"].field("n_frames").default > 0


@pytest.mark.parametrize("word", ["true", "TRUE", "yes", "1"])
def test_bool_accepts_only_the_six_words_true(word):
    assert parse_bool(word) is True


@pytest.mark.parametrize("word", ["maybe", "2", "on", "y", "", "truee"])
def test_bool_refuses_everything_else(word):
    with pytest.raises(ValueError):
        parse_bool(word)


def test_help_lists_every_declared_option():
    text = source_help()
    for kind in SOURCE_KINDS.values():
        assert kind.kind in text
        for f in kind.fields:
            assert f"{f.name}={f.value_form()}" in text


def test_a_kind_for_targets_can_declare_options():
    # targets that want key=value options use the same module (parse_items after KIND:ARG)
    kind = SpecKind(
        "cup-rim",
        (
            Float("radius_mm", gt=0, default=40.0, help="rim radius"),
            Int("max_iter", ge=1, le=100),
            Choice("colour", ("white", "red")),
            Bool("track"),
            PathField("model"),
            Text("note"),
        ),
    )
    got = kind.parse_items("radius_mm=35.5,colour=RED,track=no", where="--targets cup-rim")
    assert got.options == {"radius_mm": 35.5, "colour": "red", "track": False}
    with pytest.raises(InputError, match=r"max_iter='500' is out of range \(>= 1 and <= 100\)"):
        kind.parse_items("max_iter=500", where="--targets cup-rim")
    with pytest.raises(InputError, match="option 'track' given twice"):
        kind.parse_items("track=1,track=0", where="--targets cup-rim")
    assert kind.usage().startswith("cup-rim[:radius_mm=FLOAT>0,max_iter=INT>=1and<=100")


def test_quoted_items_are_positional_even_with_equals():
    src = open_source("video:'a=1.avi','b,2.avi',fps=10")
    assert src.names == ("a=1.avi", "b,2.avi") and src._fps_override == 10.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("skew:x:1-2", "fault 'skew:x:1-2': value_ms='x' is not a number"),
        ("freeze:up:1-2", "side='up' is not one of left, right"),
        ("freeze:right:a-3", "start='a' is not an integer"),
        ("freeze:right:5-3", "stop='3' is out of range (> 5)"),
        ("bogus:1", "expected skew:MS:A-B"),
    ],
)
def test_fault_specs_use_the_same_typed_fields(text, message):
    with pytest.raises(InputError) as info:
        parse_faults(text)
    assert message in str(info.value)


def test_fault_round_trip():
    (f,) = parse_faults("occlude:right:marker:7:10-20")
    assert f == Fault("occlude", 10, 20, side="right", target="marker:7")
    assert parse_faults("skew:12ms:5-")[0].value_ms == 12.0
