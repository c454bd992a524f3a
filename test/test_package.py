"""Package layout and documentation stay true."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_parameter_tables_script_checks_docs_parameters_md():
    """scripts/readme_params.py --check as a user runs it (the in-process staleness check of
    docs/parameters.md is test_docs.py::test_parameter_tables_in_docs_are_current)."""
    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, 'scripts', 'readme_params.py'), '--check'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout


def test_package_xml_format_3_ament_python():
    root = ET.parse(os.path.join(ROOT, 'package.xml')).getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'robot_hinf_control'
    assert root.find('export').findtext('build_type') == 'ament_python'
    assert os.path.isfile(os.path.join(ROOT, 'resource', 'robot_hinf_control'))


def test_core_imports_without_rclpy():
    code = (
        'import sys, robot_hinf_control.control.laws, robot_hinf_control.simulation.simulate, robot_hinf_control.analysis.metrics, '
        'robot_hinf_control.simulation.experiment, robot_hinf_control.control.storage, robot_hinf_control.model.plant; '
        'assert "rclpy" not in sys.modules, "core imported rclpy"'
    )
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
