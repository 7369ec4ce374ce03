# Copyright 2026 auv_fault_recovery contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Paths of the repository for tests: what the linters check, where console scripts are."""

from pathlib import Path
import sys

REPO_ROOT = Path(__file__).resolve().parent.parent
LINT_PATHS = ['auv_fault_recovery', 'test', 'bench', 'launch', 'setup.py']
PACKAGE = 'auv_fault_recovery'


def lint_paths() -> list[str]:
    """Return the absolute lint paths that exist (bench/ may not exist yet)."""
    return [str(REPO_ROOT / p) for p in LINT_PATHS if (REPO_ROOT / p).exists()]


def console_script(name: str) -> Path:
    """Find a console script: beside the interpreter (venv) or in lib/<package> (colcon)."""
    candidates = [Path(sys.executable).parent / name]
    try:
        from ament_index_python.packages import get_package_prefix

        candidates.append(Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE / name)
    except (ImportError, LookupError, OSError):
        pass
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'console script {name} not found in {candidates}')
