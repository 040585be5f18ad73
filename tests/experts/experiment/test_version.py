"""The provenance helpers: the code label and the machine label of benchmark pages."""

import os
import platform

from experts.experiment.version import code_label, cpu_model, machine_label


def test_cpu_model_reads_the_model_name(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7551 32-Core Processor\n\n")
    assert cpu_model(info) == "AMD EPYC 7551 32-Core Processor"


def test_cpu_model_falls_back_without_a_model_name(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t:   \n")
    assert cpu_model(info) == (platform.processor() or platform.machine() or "unknown CPU")
    assert cpu_model(tmp_path / "missing") == cpu_model(info)


def test_machine_label_names_the_cpu_count_and_architecture():
    label = machine_label()
    assert label.startswith(cpu_model())
    assert label.endswith(f", {os.cpu_count()} logical CPUs, {platform.machine()}")


def test_code_label_names_the_package_and_commit():
    assert code_label().startswith("hrc-game ") and "(git " in code_label()
