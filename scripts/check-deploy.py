#!/usr/bin/env python3
"""Checks the deployment files without a Docker engine or a cluster.

  scripts/check-deploy.py                  compose config + yamllint + JSON + chart structure
  scripts/check-deploy.py --bin-dir DIR    also: every flag, environment variable and port
                                           named in the compose files, Dockerfile and chart
                                           exists in the --help of the binary it is given to

Exits non-zero with one line per problem.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPOSE_FILES = [["docker/compose.yaml"], ["docker/compose.yaml", "docker/compose.cpu.yaml"]]
YAML_FILES = ["docker/compose.yaml", "docker/compose.cpu.yaml", "docker/prometheus/prometheus.yml",
              "docker/grafana/provisioning/datasources/prometheus.yaml",
              "docker/grafana/provisioning/dashboards/slamcast.yaml",
              "helm/slamcast/Chart.yaml", "helm/slamcast/values.yaml", ".yamllint.yaml"]
# Which binary receives the settings of each compose service / chart template / image target.
BINARY_OF = {"gateway": "slamcast-gateway", "model-server": "slamcast-model-server",
             "reconstruction": "slamcast-reconstruction", "reconstruction-cpu": "slamcast-reconstruction"}

problems = []


def problem(msg):
    problems.append(msg)


def env_to_flag(name):
    return "--" + name[len("SLAMCAST_"):].lower().replace("_", "-")


def check_compose():
    secret = os.path.join(ROOT, "docker/secrets/token-secret")
    created = False
    if not os.path.exists(secret):  # compose wants the secret file to exist
        os.makedirs(os.path.dirname(secret), exist_ok=True)
        with open(secret, "w") as f:
            f.write("check-deploy-placeholder\n")
        created = True
    try:
        for files in COMPOSE_FILES:
            cmd = ["docker-compose"] + sum([["-f", os.path.join(ROOT, f)] for f in files], []) + ["config", "-q"]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                problem(f"docker-compose config {' '.join(files)}: {r.stderr.strip()}")
    finally:
        if created:
            os.remove(secret)


def check_yaml_and_json():
    r = subprocess.run(["yamllint", "-c", os.path.join(ROOT, ".yamllint.yaml")] +
                       [os.path.join(ROOT, f) for f in YAML_FILES], capture_output=True, text=True)
    if r.returncode != 0:
        problem("yamllint:\n" + r.stdout.strip())
    for path in ["docker/grafana/dashboards/slamcast.json"]:
        try:
            with open(os.path.join(ROOT, path)) as f:
                json.load(f)
        except ValueError as e:
            problem(f"{path}: invalid JSON: {e}")


def check_chart_structure():
    """Go templates cannot be rendered without helm; check what can be checked."""
    tdir = os.path.join(ROOT, "helm/slamcast/templates")
    for name in sorted(os.listdir(tdir)):
        text = open(os.path.join(tdir, name)).read()
        opens = len(re.findall(r"\{\{-?\s*(if|range|with|define)\b", text))
        ends = len(re.findall(r"\{\{-?\s*end\s*-?\}\}", text))
        if opens != ends:
            problem(f"helm/slamcast/templates/{name}: {opens} blocks opened, {ends} closed")
        for m in re.finditer(r"\.Values\.([A-Za-z0-9_.]+)", text):
            if not values_has(m.group(1)):
                problem(f"helm/slamcast/templates/{name}: .Values.{m.group(1)} is not in values.yaml")


_values = None


def values_has(path):
    global _values
    if _values is None:
        import yaml
        with open(os.path.join(ROOT, "helm/slamcast/values.yaml")) as f:
            _values = yaml.safe_load(f)
    node = _values
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def settings_from_compose():
    """(binary, env var or flag, value) triples from the compose files."""
    import yaml
    out = []
    for path in ["docker/compose.yaml", "docker/compose.cpu.yaml"]:
        with open(os.path.join(ROOT, path)) as f:
            doc = yaml.safe_load(f)
        for svc, spec in (doc.get("services") or {}).items():
            binary = BINARY_OF.get(svc)
            if not binary:
                continue
            for k, v in (spec.get("environment") or {}).items():
                if k.startswith("SLAMCAST_"):
                    out.append((binary, k, str(v), path))
    return out


def settings_from_chart():
    out = []
    tdir = os.path.join(ROOT, "helm/slamcast/templates")
    for name in sorted(os.listdir(tdir)):
        component = name.split(".")[0]
        binary = BINARY_OF.get(component)
        text = open(os.path.join(tdir, name)).read()
        for m in re.finditer(r"name:\s*(SLAMCAST_[A-Z0-9_]+)", text):
            if binary:
                out.append((binary, m.group(1), "", f"helm/slamcast/templates/{name}"))
        if name == "_helpers.tpl":  # common env goes to every server
            for m in re.finditer(r"name:\s*(SLAMCAST_[A-Z0-9_]+)", text):
                for b in sorted(set(BINARY_OF.values())):
                    out.append((b, m.group(1), "", "helm/slamcast/templates/_helpers.tpl"))
    return out


def settings_from_dockerfile():
    out = []
    text = open(os.path.join(ROOT, "docker/Dockerfile")).read()
    stages = re.split(r"^FROM\s+", text, flags=re.M)
    for stage in stages[1:]:
        m = re.match(r"\S+\s+AS\s+(\S+)", stage)
        target = m.group(1) if m else ""
        binary = BINARY_OF.get(target)
        if not binary:
            continue
        for env in re.finditer(r"^ENV\s+(.*)$", stage, flags=re.M):
            for k, v in re.findall(r"(SLAMCAST_[A-Z0-9_]+)=(\S+)", env.group(1)):
                out.append((binary, k, v, f"docker/Dockerfile ({target})"))
        for hc in re.finditer(r'CMD \["(slamcast-[a-z-]+)"((?:, "[^"]*")*)\]', stage):
            tool = hc.group(1)
            for flag in re.findall(r'"(--[a-z-]+)"', hc.group(2)):
                out.append((tool, flag, "", f"docker/Dockerfile ({target}) HEALTHCHECK"))
    return out


def chart_ports():
    import yaml
    with open(os.path.join(ROOT, "helm/slamcast/values.yaml")) as f:
        values = yaml.safe_load(f)
    keys = {"gateway": "slamcast-gateway", "modelServer": "slamcast-model-server",
            "reconstruction": "slamcast-reconstruction"}
    return [(b, str(values[k][p]), f"helm/slamcast/values.yaml {k}.{p}") for k, b in keys.items()
            for p in ("port", "metricsPort")]


def check_against_help(bin_dir):
    helps = {}

    def help_of(binary):
        if binary not in helps:
            exe = os.path.join(bin_dir, binary)
            if not os.path.exists(exe):
                problem(f"{binary}: not found in {bin_dir}")
                helps[binary] = None
            else:
                r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=30)
                if r.returncode != 0:
                    problem(f"{binary} --help exited with {r.returncode}")
                helps[binary] = r.stdout + r.stderr
        return helps[binary]

    settings = settings_from_compose() + settings_from_chart() + settings_from_dockerfile()
    if not settings:
        problem("no settings found in the deployment files")
    for binary, name, value, where in settings:
        text = help_of(binary)
        if text is None:
            continue
        if name.startswith("SLAMCAST_"):
            if name not in text:
                problem(f"{where}: {name} is not in `{binary} --help`")
            if env_to_flag(name) not in text:
                problem(f"{where}: {env_to_flag(name)} (for {name}) is not in `{binary} --help`")
            port = re.fullmatch(r"[^:]*:(\d+)", value or "")
            if name.endswith("LISTEN") and port and port.group(1) not in text:
                problem(f"{where}: port {port.group(1)} of {name} is not the default in `{binary} --help`")
        elif name not in text:
            problem(f"{where}: {name} is not in `{binary} --help`")
    for binary, port, where in chart_ports():
        text = help_of(binary)
        if text is not None and port not in text:
            problem(f"{where}: port {port} is not the default in `{binary} --help`")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin-dir", help="directory with the built slamcast binaries")
    args = ap.parse_args()
    for tool in ("docker-compose", "yamllint"):
        if not shutil.which(tool):
            problem(f"{tool} is not installed (scripts/install-deps.sh installs it)")
    if not problems:
        check_compose()
        check_yaml_and_json()
    check_chart_structure()
    if args.bin_dir:
        check_against_help(args.bin_dir)
    for p in problems:
        print("check-deploy:", p)
    if problems:
        return 1
    print("check-deploy: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
