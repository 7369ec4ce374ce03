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

"""Every Python file starts with the project's Apache-2.0 copyright header."""

from pathlib import Path

import pytest
from repo_paths import lint_paths

HEADER = """\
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
"""


def python_files() -> list[Path]:
    """Return the .py files under the lint paths (empty files are skipped by the test)."""
    files: list[Path] = []
    for path in map(Path, lint_paths()):
        files += [path] if path.is_file() else sorted(path.rglob('*.py'))
    return files


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright() -> None:
    wrong = []
    for path in python_files():
        text = path.read_text(encoding='utf-8')
        if text.startswith('#!'):  # a shebang line may come first
            text = text.partition('\n')[2]
        if text.strip() and not text.startswith(HEADER):
            wrong.append(str(path))
    assert not wrong, 'Missing or wrong copyright header in:\n' + '\n'.join(wrong)
