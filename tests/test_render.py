"""trairl render: episodes of a policy written offscreen as GIF or MP4."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from gym_trairl.cli import main
from gym_trairl.render import load_policy, record

CHEETAH = "TraIRLHalfCheetah-NoDisability-v0"


def test_a_gif_holds_one_frame_per_kept_step_and_the_true_return(tmp_path):
    policy, label = load_policy("expert", CHEETAH)
    result = record(
        CHEETAH, policy, tmp_path / "cheetah.gif", max_steps=12, every=3, width=64, height=48
    )
    assert label == "expert" and result["lengths"] == [12]
    with Image.open(tmp_path / "cheetah.gif") as gif:
        assert gif.n_frames == result["frames"] == 1 + 12 // 3
        assert gif.size == (64, 48)
    assert np.isfinite(result["returns"][0])
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left


def test_an_mp4_is_written_when_imageio_ffmpeg_is_installed(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    result = record(CHEETAH, None, tmp_path / "random.mp4", max_steps=8, width=64, height=48)
    data = (tmp_path / "random.mp4").read_bytes()
    assert result["frames"] == 9 and data[4:8] == b"ftyp"  # an MP4 container


def test_the_command_takes_a_transfer_run_folder(tmp_path, cheetah_reward_file, capsys):
    from gym_trairl.irl import get_config
    from gym_trairl.irl.transfer import transfer

    transfer(CHEETAH, cheetah_reward_file, get_config("smoke"), tmp_path / "t", progress=False)
    out = tmp_path / "policy.gif"
    args = ["render", CHEETAH, "--policy", str(tmp_path / "t"), "--out", str(out)]
    assert main([*args, "--steps", "4", "--width", "32", "--height", "32"]) == 0
    assert out.exists() and "5 frames" in capsys.readouterr().out


def test_bad_outputs_and_policies_are_named(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"should end in .gif or .mp4, found 'x.avi'"):
        record(CHEETAH, None, tmp_path / "x.avi")
    code = main(["render", CHEETAH, "--policy", str(tmp_path), "--out", str(tmp_path / "a.gif")])
    assert code == 2 and "no policy at" in capsys.readouterr().err
