"""The suite's own rules: each test says in a docstring what it checks, and no test cites an issue number."""

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent

# A tracker's numbers mean nothing to a reader of the repository: a test says what it relies on instead.
# Matches "issue" or "issues", any case, an optional "#" and a number, in code, comments and docstrings.
ISSUE_CITATION = re.compile(r"\bissues? ?#?\d", re.IGNORECASE)


def _test_functions(tree: ast.Module):
    """The functions pytest collects: module-level test* functions and the test* methods of Test* classes."""
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name.startswith("test"):
            yield node
        elif isinstance(node, ast.ClassDef) and node.name.startswith("Test"):
            yield from (item for item in node.body
                        if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and item.name.startswith("test"))


def problems(source: str, name: str) -> list[str]:
    """'name:line: what is wrong' for a module without a docstring, each test function without one, and
    each line that cites an issue number."""
    tree = ast.parse(source, filename=name)
    found = []
    if not (ast.get_docstring(tree) or "").strip():
        found.append(f"{name}:1: the module has no docstring")
    for node in _test_functions(tree):
        if not (ast.get_docstring(node) or "").strip():
            found.append(f"{name}:{node.lineno}: {node.name} has no docstring saying what it checks")
    for number, line in enumerate(source.splitlines(), start=1):
        if ISSUE_CITATION.search(line):
            found.append(f"{name}:{number}: cites an issue number: {line.strip()}")
    return found


def test_every_test_says_what_it_checks_and_none_cites_an_issue():
    """Every tests/*.py has a module docstring, every test function a docstring, and no line cites an issue
    number; the failure lists each offence as file:line."""
    files = sorted(TESTS.glob("*.py"))
    assert len(files) > 30  # the suite itself, not an empty folder
    found = [p for path in files for p in problems(path.read_text(encoding="utf-8"), f"tests/{path.name}")]
    assert not found, "\n".join(found)


def cited(text: str) -> str:
    """text with its <issue> and <Issue> filled in: spelt out here, this file's own lines would cite issues."""
    return text.replace("<issue>", "issue").replace("<Issue>", "Issue")


BAD = cited(
    'import pytest\n'                                              # 1: no module docstring
    '\n'
    'def helper():\n'                                              # 3: not a test: needs none
    '    return 1\n'
    '\n'
    'def test_without_a_docstring():\n'                            # 6
    '    assert helper() == 1  # see <issue> 12\n'                 # 7
    '\n'
    'def test_with_a_docstring():\n'                               # 9
    '    """Checks the sizes the benchmark quotes (<Issue> #3)."""\n'  # 10: a docstring, but a citation
    '    assert True\n'
    '\n'
    'class TestGroup:\n'                                           # 13
    '    def test_method(self):\n'                                 # 14
    '        pass\n'
    '\n'
    '    def other(self):\n'                                       # 17: not collected
    '        pass\n'
    '\n'
    'async def test_async():\n'                                    # 20
    '    """"""\n'                                                 # 21: empty counts as none
    '\n'
    'def test_names_the_issue_sizes():\n'                          # 23: "issue" without a number is fine
    '    """The scenes the speed targets are quoted for, as issues of the report list them."""\n'
)


def test_the_check_names_each_offence_of_a_bad_file():
    """On a deliberately bad source string the check reports exactly its offences, each as name:line: the
    missing module docstring, the test function, method and async test without (or with an empty)
    docstring, and the two issue citations; helpers, non-test methods and 'issue' without a number pass."""
    assert problems(BAD, "bad.py") == [
        "bad.py:1: the module has no docstring",
        "bad.py:6: test_without_a_docstring has no docstring saying what it checks",
        "bad.py:14: test_method has no docstring saying what it checks",
        "bad.py:20: test_async has no docstring saying what it checks",
        cited("bad.py:7: cites an issue number: assert helper() == 1  # see <issue> 12"),
        cited('bad.py:10: cites an issue number: """Checks the sizes the benchmark quotes (<Issue> #3)."""'),
    ]
    fixed = ('"""A good file."""\n\n\ndef test_it():\n    """What it checks, and why it matters."""\n'
             '    assert 1 + 1 == 2  # the closed form\n')
    assert problems(fixed, "good.py") == []
