"""Tools that fly and measure: offline studies, the SIL runner, the campaign, benchmarks."""
