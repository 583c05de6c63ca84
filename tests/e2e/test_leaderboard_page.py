"""The leaderboard page in a real browser: headless Chromium (Debian's package) loads reports/index.html from
the file system; its tables are there, a column sorts when its header is clicked, its figures load; a
screenshot is saved beside it (reports/index.png). Each cell shows its bootstrap interval over seeds; each row
links to its MLflow runs in the page's list of runs, with their configs."""

import shutil
from pathlib import Path

import pytest

from harness.report.build import build_reports
from harness.tracking import JobRecord, Tracker

CHROMIUM, DRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
HOW = "install Debian's Chromium and its driver: apt-get install -y chromium chromium-driver (.ci/run does)"


def browser():
    if not (shutil.which("chromium") or shutil.which(CHROMIUM)) or not shutil.which("chromedriver"):
        pytest.fail(f"no headless Chromium here: {HOW}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1300,1600"):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver") or DRIVER), options=options)


def log(tracker, seed, w, learnt):
    tags = {"suite": "gridworld-cfg", "budget": "smoke", "method": "discretised", "arch": "mlp_sieve",
            "sampler": f'{{"w": {w}}}', "seed": str(seed), "env": "gridworld-v0", "dataset": "gridworld",
            "dataset_fingerprint": "aaaaaaaaaaaa"}
    metrics = {"w": w, "p_o1_given_right": 1.0, "p_o1_given_straight": 0.31,
               "guided_p_right_o1": 0.1 + 0.1 * w, "learnt_p_right_o1": learnt,
               "abs_error": abs(learnt - 0.1 - 0.1 * w)}
    tracker.log_job(JobRecord(f"gridworld-cfg__gridworld-v0__discretised__mlp_sieve__w={w}__s{seed}__smoke__00000000",
                              "gridworld-cfg", "FINISHED", {"budget": {"precision": "float32"}}, metrics,
                              tags))


def test_the_page_loads_sorts_and_shows_its_figures(tmp_path):
    from selenium.webdriver.common.by import By

    tracker = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    for seed, w, learnt in [(0, 0.0, 0.11), (1, 0.0, 0.13), (0, 4.0, 0.54), (1, 4.0, 0.56), (0, 1.0, 0.24),
                            (1, 1.0, 0.26)]:
        log(tracker, seed, w, learnt)
    out = tmp_path / "reports"
    build_reports(tracker, out, results=tmp_path / "results")
    driver = browser()
    try:
        driver.get((out / "index.html").as_uri())
        table = driver.find_element(By.ID, "gridworld_cfg")
        heads = table.find_elements(By.TAG_NAME, "th")

        def column(i):
            return [r.find_elements(By.TAG_NAME, "td")[i].text.split("\n")[0]
                    for r in table.find_elements(By.CSS_SELECTOR, "tbody tr")]

        learnt = [h.text.split(" ")[0] for h in heads].index("Learnt")
        # the suite's order: w = 0, 1, 4
        assert column(learnt) == ["0.120 ± 0.010", "0.250 ± 0.010", "0.550 ± 0.010"]
        first = table.find_elements(By.CSS_SELECTOR, "tbody tr")[0].find_elements(By.TAG_NAME, "td")
        # 2 seeds, bootstrap
        assert first[learnt].find_element(By.CSS_SELECTOR, "small.ci").text == "[0.110, 0.130]"
        heads[learnt].click()
        assert column(learnt)[0] == "0.120 ± 0.010" and "sorted-asc" in heads[learnt].get_attribute("class")
        heads[learnt].click()
        assert column(learnt)[0] == "0.550 ± 0.010"  # descending on the second click
        heads[0].click()
        assert column(0) == ["0", "1", "4"]  # a label column sorts by its numbers
        # a row's runs link to their entries in the page's list of runs, each with its job id and config
        links = (table.find_elements(By.CSS_SELECTOR, "tbody tr")[0]
                 .find_elements(By.CSS_SELECTOR, "td.runs a"))
        assert len(links) == 2
        run_id = links[1].get_attribute("href").split("#run-")[1]
        links[1].click()
        entry = driver.find_element(By.ID, f"run-{run_id}")
        assert driver.execute_script("return window.location.hash") == f"#run-{run_id}"
        assert "gridworld-cfg__gridworld-v0__discretised__mlp_sieve__w=0.0__s" in entry.text
        assert "budget.precision=float32" in entry.get_attribute("innerHTML")
        images = driver.find_elements(By.TAG_NAME, "img")
        assert images and all(driver.execute_script("return arguments[0].complete && "
                                                    "arguments[0].naturalWidth > 0", i)
                              for i in images)
        assert "harness leaderboard" in driver.title
        # the page's runs table lies beside it (a page built from an export or copied elsewhere keeps it)
        csv_link = driver.find_element(By.CSS_SELECTOR, 'a[href="runs.csv"]').get_attribute("href")
        assert Path(csv_link.removeprefix("file://")) == out / "runs.csv" and (out / "runs.csv").is_file()
        assert (tmp_path / "results" / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()
        driver.save_screenshot(str(out / "index.png"))
    finally:
        driver.quit()
    assert (out / "index.png").stat().st_size > 10_000
