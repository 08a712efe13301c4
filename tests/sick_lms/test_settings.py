"""Every bridge refuses bad device settings with exit code 2, before opening a session or a device."""

import importlib

import pytest


@pytest.mark.parametrize("module, args", [
    ("services.sick_lms", ["--baud", "115200"]),
    ("services.sick_lms", ["--resolution", "0.25"]),
    ("services.segway_rmp", ["--command-rate", "500"]),
    ("services.segway_rmp", ["--velocity-scale", "17"]),
    ("services.kuka_fri", ["--bind", "nohost"]),
    ("services.kuka_fri", ["--bind", "127.0.0.1:70000"]),
    ("services.kuka_fri", ["--publish-rate", "0"]),
])
def test_bad_device_settings_refuse_to_start(module, args, capsys):
    main = importlib.import_module(module + ".service").main
    assert main(args) == 2  # refused before any session or device is opened
    assert module.split(".")[1] in capsys.readouterr().err
