"""Campaign results -> reports and regression verdicts. Never simulates. Built in issue 6."""
