from escortctl.cli import app

app()
