import pytest

from tests._scripts import load_script


@pytest.mark.parametrize(("words", "message"), [(["--envs", "1"], "--envs 1: give 2 at least"),
                                                (["--caps", "none", "big"], "--caps big: give max_texture_size values as ints")])
def test_bad_words_are_named_before_any_env_is_built(words, message, capsys):
    with pytest.raises(SystemExit):
        load_script("bench/env_memory.py").main(words)
    assert message in capsys.readouterr().err
