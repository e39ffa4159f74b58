from lopf.cli import app

app(prog_name="lopf")
