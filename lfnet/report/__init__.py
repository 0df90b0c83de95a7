"""The report: sections assembled from an evaluation folder (:mod:`.build`), figures (:mod:`.figures`),
tables (:mod:`.tables`) and Markdown/HTML markup (:mod:`.markup`)."""
