"""A generated page names the commit its run started at, not one that landed meanwhile."""
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RUN = """
import subprocess, sys
sys.path.insert(0, ".")
from experiments import common            # the run starts: its commit is read now
subprocess.run(["git", "commit", "-q", "--allow-empty", "-m", "landed meanwhile"], check=True)
print(common.markdown_header("python experiments/x.py"))
print("HEAD", common.git_commit())
"""


def git(repo, *args):
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                          text=True).stdout.strip()


def test_a_page_names_the_commit_its_run_started_at(tmp_path):
    repo = tmp_path / "repo"
    (repo / "experiments").mkdir(parents=True)
    shutil.copy(ROOT / "experiments" / "common.py", repo / "experiments" / "common.py")
    (repo / "experiments" / "__init__.py").write_text("")
    git(repo, "init", "-q")
    git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "start")
    started = git(repo, "rev-parse", "--short", "HEAD")
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t", "PATH": "/usr/bin:/bin:/usr/local/bin"}
    out = subprocess.run([sys.executable, "-c", RUN], cwd=repo, env=env, check=True,
                         capture_output=True, text=True).stdout
    head = out.split("HEAD ", 1)[1].strip()
    assert head != started                      # a commit did land during the run
    assert f"at commit {started} on" in out and head not in out.split("HEAD ", 1)[0]
