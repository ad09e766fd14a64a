from spfactory.cli import app

app(prog_name="spfactory")
