# preset "default": the PipelineConfig defaults as they are (the README's tables).
{}
