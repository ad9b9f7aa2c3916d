# A whole order: every item's result and where its report was written.

string order_id
PackedItem[] items           # the items packed or tried, in order (those of a resumed run included)
bool completed               # every item placed
bool cancelled               # cancelled by its sender between two items
string report_dir            # report.md, results.json and figures ("" when refused before it began)
float64 seconds
string error                 # why it was refused, stopped or incomplete ("" when completed)
